# trackplan: the HTTP service in a slim image, run as a non-root user.
#   docker build -t trackplan .
#   docker run -p 8000:8000 -v trackplan-data:/data trackplan
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    NUMBA_CACHE_DIR=/opt/trackplan/numba-cache \
    TRACKPLAN_DB=/data/trackplan.db

WORKDIR /opt/trackplan

# Dependencies first, read from pyproject.toml alone: this layer is rebuilt only when the
# dependency list changes, not on every source edit.
COPY pyproject.toml ./
RUN python -c "import tomllib; deps = tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']; open('/tmp/requirements.txt', 'w').write('\n'.join(deps) + '\n')" \
    && pip install --no-cache-dir -r /tmp/requirements.txt \
    && rm /tmp/requirements.txt

# The project itself (no dependency resolution: they are installed above).
COPY README.md ./
COPY trackplan ./trackplan
COPY planner ./planner
COPY control ./control
COPY app ./app
RUN pip install --no-cache-dir --no-deps . \
    && groupadd --system --gid 10001 trackplan \
    && useradd --system --uid 10001 --gid 10001 --no-create-home --shell /usr/sbin/nologin trackplan \
    && mkdir -p /data "$NUMBA_CACHE_DIR"

# Warm the compiled caches at build time: a tiny plan with each timing method compiles the
# numba search (its cache files land in NUMBA_CACHE_DIR) so a new worker loads them instead
# of compiling; CasADi solvers are built per process at start-up by the same warm-up.
RUN python -c "from trackplan.app.workers import warm; warm()" \
    && chown -R 10001:10001 "$NUMBA_CACHE_DIR" /data

USER 10001:10001
VOLUME ["/data"]
EXPOSE 8000

# /livez answers as soon as the server runs; python's urllib, so the image needs no curl.
HEALTHCHECK --interval=15s --timeout=3s --start-period=60s --retries=3 \
    CMD ["python", "-c", "import sys, urllib.request; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/livez', timeout=2).status == 200 else 1)"]

# Exec form: the server is PID 1 and receives SIGTERM itself (graceful drain).
STOPSIGNAL SIGTERM
CMD ["trackplan", "serve", "--host", "0.0.0.0", "--port", "8000"]
