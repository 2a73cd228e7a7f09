/* trackplan viewer: plain JavaScript on canvas, served by trackplan itself.
 *
 * Frames: the map image has one pixel per cell, TOP row first (GET /v1/maps/{id}/image).
 * Everything on the map is drawn in IMAGE coordinates (u right, v down, one unit per cell);
 * world poses (m, y up, yaw counter-clockwise; the map's origin is the lower-left corner of its
 * lower-left cell) go through w2i / i2w, and the view is one scale + translation (wheel zooms
 * about the cursor, drag pans). The map is decoded once into an offscreen canvas; paths are
 * Path2D objects built once per plan, so a frame is a few drawImage / stroke calls whatever
 * the zoom.
 *
 * The drawing state is mirrored in data attributes (on #map-canvas and on each .chart) so
 * tests can check what is drawn without reading pixels.
 */
(() => {
  'use strict';

  const $ = (id) => document.getElementById(id);
  const canvas = $('map-canvas');
  const ctx = canvas.getContext('2d');

  const VIRIDIS = [[68, 1, 84], [72, 40, 120], [62, 74, 137], [49, 104, 142], [38, 130, 142],
    [31, 158, 137], [53, 183, 121], [109, 205, 89], [180, 222, 44], [253, 231, 37]];
  const SPEED_BINS = 48;
  const COLORS = {
    grid: '#3b6fd6', tracked: '#c2188b', start: '#1b8a3a', goal: '#c62828', key: '#2460c8',
    passed: '#2e7d32', removed: '#e08600', problem: '#d50000', footprint: 'rgba(20,40,90,.55)',
    robot: 'rgba(36,96,200,.35)', limit: '#d32f2f',
  };

  /** Everything the page knows. */
  const S = {
    map: null, // {map_id?, name, rows, cols, resolution, origin: {x, y, yaw}}
    mapCanvas: null, // offscreen canvas: the plain map image
    inflCanvas: null, // offscreen canvas: the map with the inflation tints
    inflKey: '',
    mapToken: 0,
    view: { scale: 1, tx: 0, ty: 0 },
    dpr: 1,
    tool: 'start',
    start: null, goal: null, keys: [], // world {x, y}
    request: null, plan: null, sim: null, stale: false,
    traj: null, // derived arrays of the plan's samples
    track: null, // derived arrays of the replay's samples
    paths: {}, // Path2D objects in image coordinates
    speedRange: [0, 1],
    t: 0, playing: false, lastNow: 0,
    places: [], flagged: { start: false, goal: false, keys: new Set() },
    zoneSet: null, // the map's VDA 5050 zone set (GET /v1/maps/{id}/zones), or null
    zonePaths: [], // [{zone, path: Path2D in image coordinates, style, centre: world [x, y]}]
    drawQueued: false,
  };

  /** How each VDA 5050 zone type is drawn (fill, outline, dashed for the ones that change
   * nothing in a plan). */
  const ZONE_STYLES = {
    BLOCKED: { fill: 'rgba(110,0,0,.38)', stroke: '#7a0000' },
    SPEED_LIMIT: { fill: 'rgba(255,196,0,.28)', stroke: '#a87f00' },
    PENALTY: { fill: 'rgba(214,90,0,.22)', stroke: '#b34700' },
    PRIORITY: { fill: 'rgba(0,150,80,.22)', stroke: '#00703a' },
    DIRECTED: { fill: 'rgba(0,110,220,.18)', stroke: '#0058b0' },
    BIDIRECTED: { fill: 'rgba(0,110,220,.12)', stroke: '#0058b0' },
    OTHER: { fill: 'rgba(110,110,110,.16)', stroke: '#555', dash: true },
  };

  // ------------------------------------------------------------------ small helpers
  const isNum = (v) => typeof v === 'number' && Number.isFinite(v);
  const clamp = (v, lo, hi) => Math.min(hi, Math.max(lo, v));
  const fmt = (v, d = 2) => (isNum(v) ? v.toFixed(d) : '–');

  function numberOf(id) {
    const el = $(id);
    const text = (el.value || '').trim();
    if (text === '') return null;
    const v = Number(text);
    return Number.isFinite(v) ? v : null;
  }

  function setStatus(text, state = 'idle') {
    const el = $('status');
    el.textContent = text;
    el.dataset.state = state;
  }

  class ProblemError extends Error {
    constructor(doc, status) {
      super(doc && doc.title ? doc.title : 'Error');
      this.doc = doc || {};
      this.status = status ?? this.doc.status;
    }
  }

  /** fetch() that throws ProblemError with the problem document on any non-2xx answer. */
  async function api(method, path, body) {
    const opts = { method, headers: { Accept: 'application/json, application/problem+json' } };
    if (body instanceof FormData) {
      opts.body = body;
    } else if (body !== undefined) {
      opts.body = JSON.stringify(body);
      opts.headers['Content-Type'] = 'application/json';
    }
    let response;
    try {
      response = await fetch(path, opts);
    } catch (err) {
      throw new ProblemError({ title: 'Network error', detail: `${method} ${path}: ${err}` }, 0);
    }
    if (!response.ok) {
      let doc = null;
      try { doc = await response.json(); } catch (_) { doc = null; }
      if (!doc || typeof doc !== 'object') {
        doc = { title: response.statusText || `HTTP ${response.status}`,
          detail: `${method} ${path} answered ${response.status}`, status: response.status };
      }
      throw new ProblemError(doc, response.status);
    }
    return response;
  }

  // ------------------------------------------------------------------ frames
  function yawCS() {
    const yaw = (S.map && S.map.origin && S.map.origin.yaw) || 0;
    return [Math.cos(yaw), Math.sin(yaw)];
  }

  /** world (x, y) m -> image (u, v) cells, v down from the top edge. */
  function w2i(x, y) {
    const m = S.map;
    const [c, s] = yawCS();
    const dx = x - m.origin.x;
    const dy = y - m.origin.y;
    return [(c * dx + s * dy) / m.resolution, m.rows - (-s * dx + c * dy) / m.resolution];
  }

  /** image (u, v) -> world (x, y). */
  function i2w(u, v) {
    const m = S.map;
    const [c, s] = yawCS();
    const lu = u * m.resolution;
    const lv = (m.rows - v) * m.resolution;
    return [m.origin.x + c * lu - s * lv, m.origin.y + s * lu + c * lv];
  }

  const i2s = (u, v) => [u * S.view.scale + S.view.tx, v * S.view.scale + S.view.ty];
  const s2i = (sx, sy) => [(sx - S.view.tx) / S.view.scale, (sy - S.view.ty) / S.view.scale];
  /** A world heading as an image-frame angle (v down, so the sense flips). */
  const headingI = (theta) => -(theta - ((S.map && S.map.origin.yaw) || 0));

  // ------------------------------------------------------------------ view
  function resize() {
    const rect = canvas.getBoundingClientRect();
    S.dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(rect.width * S.dpr));
    const h = Math.max(1, Math.round(rect.height * S.dpr));
    if (canvas.width !== w || canvas.height !== h) {
      canvas.width = w;
      canvas.height = h;
    }
    scheduleDraw();
    for (const chart of CHARTS.values()) chart.render();
  }

  function fit() {
    if (!S.map) return;
    const rect = canvas.getBoundingClientRect();
    const scale = 0.94 * Math.min(rect.width / S.map.cols, rect.height / S.map.rows);
    S.view.scale = scale > 0 ? scale : 1;
    S.view.tx = (rect.width - S.map.cols * S.view.scale) / 2;
    S.view.ty = (rect.height - S.map.rows * S.view.scale) / 2;
    S.fitScale = S.view.scale;
    scheduleDraw();
  }

  function zoomAbout(sx, sy, factor) {
    const lo = (S.fitScale || 1) / 16;
    const hi = 80;
    const next = clamp(S.view.scale * factor, lo, hi);
    const [u, v] = s2i(sx, sy);
    S.view.scale = next;
    S.view.tx = sx - u * next;
    S.view.ty = sy - v * next;
    scheduleDraw();
  }

  function scheduleDraw() {
    if (S.drawQueued) return;
    S.drawQueued = true;
    requestAnimationFrame(() => draw());
  }

  // ------------------------------------------------------------------ drawing
  function draw() {
    S.drawQueued = false;
    const t0 = performance.now();
    const dpr = S.dpr;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    if (!S.map || !S.mapCanvas) {
      ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
      ctx.fillStyle = '#555';
      ctx.font = '14px system-ui, sans-serif';
      ctx.fillText(S.map ? 'loading the map…' : 'Choose or upload a map (left).', 20, 30);
      return;
    }
    const { scale, tx, ty } = S.view;
    const px = 1 / scale; // one CSS pixel in image units
    ctx.setTransform(dpr * scale, 0, 0, dpr * scale, dpr * tx, dpr * ty);
    ctx.imageSmoothingEnabled = false;
    const showInfl = $('show-inflation').checked && S.inflCanvas;
    ctx.drawImage(showInfl ? S.inflCanvas : S.mapCanvas, 0, 0);
    const showZones = $('show-zones').checked;
    if (showZones) drawZones(px);
    ctx.lineWidth = px;
    ctx.strokeStyle = 'rgba(0,0,0,.5)';
    ctx.strokeRect(0, 0, S.map.cols, S.map.rows);

    ctx.lineCap = 'round';
    ctx.lineJoin = 'round';
    ctx.globalAlpha = S.stale ? 0.35 : 1;
    const P = S.paths;
    if (P.footprints) {
      ctx.strokeStyle = COLORS.footprint;
      ctx.lineWidth = 1.2 * px;
      ctx.stroke(P.footprints);
    }
    if (P.grid) {
      ctx.strokeStyle = COLORS.grid;
      ctx.lineWidth = 1.5 * px;
      ctx.setLineDash([4 * px, 3 * px]);
      ctx.stroke(P.grid);
      ctx.setLineDash([]);
    }
    if (P.halo) {
      ctx.strokeStyle = 'rgba(255,255,255,.85)';
      ctx.lineWidth = 6 * px;
      ctx.stroke(P.halo);
      ctx.lineWidth = 3.5 * px;
      for (const bin of P.speed) {
        ctx.strokeStyle = bin.color;
        ctx.stroke(bin.path);
      }
    }
    if (P.tracked) {
      ctx.strokeStyle = COLORS.tracked;
      ctx.lineWidth = 1.8 * px;
      ctx.stroke(P.tracked);
    }
    ctx.globalAlpha = 1;
    drawRobots(px);

    // Markers at a constant screen size.
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    if (showZones) drawZoneLabels();
    drawPoints();
    drawPlaces();
    const ms = performance.now() - t0;
    canvas.dataset.renderMs = ms.toFixed(1);
    canvas.dataset.zoom = scale.toFixed(4);
  }

  function footprintPath(path, x, y, theta) {
    const fp = S.footprint;
    if (fp) {
      const c = Math.cos(theta);
      const s = Math.sin(theta);
      fp.forEach(([fx, fy], i) => {
        const [u, v] = w2i(x + c * fx - s * fy, y + s * fx + c * fy);
        if (i === 0) path.moveTo(u, v); else path.lineTo(u, v);
      });
      path.closePath();
      return true;
    }
    const r = S.radius / S.map.resolution;
    if (!(r > 0)) return false;
    const [u, v] = w2i(x, y);
    path.moveTo(u + r, v);
    path.arc(u, v, r, 0, 2 * Math.PI);
    return true;
  }

  function drawRobots(px) {
    if (!S.traj) return;
    const pose = poseAt(S.traj, S.t);
    drawRobot(pose, COLORS.robot, 'rgba(20,50,120,.9)', px);
    if (S.track) {
      const tracked = poseAt(S.track, S.t);
      drawRobot(tracked, 'rgba(194,24,139,.25)', COLORS.tracked, px);
    }
  }

  function drawRobot(pose, fill, stroke, px) {
    if (!pose) return;
    const body = new Path2D();
    const hasBody = footprintPath(body, pose.x, pose.y, pose.theta);
    ctx.fillStyle = fill;
    ctx.strokeStyle = stroke;
    ctx.lineWidth = 1.5 * px;
    if (hasBody) {
      ctx.fill(body);
      ctx.stroke(body);
    }
    // heading arrow, at least 14 px long
    const [u, v] = w2i(pose.x, pose.y);
    const len = Math.max(14 * px, hasBody ? (S.bodyReach / S.map.resolution) : 0);
    const a = headingI(pose.theta);
    const hu = u + Math.cos(a) * len;
    const hv = v + Math.sin(a) * len;
    ctx.beginPath();
    ctx.moveTo(u, v);
    ctx.lineTo(hu, hv);
    ctx.lineWidth = 2 * px;
    ctx.stroke();
    ctx.beginPath();
    ctx.arc(u, v, 3 * px, 0, 2 * Math.PI);
    ctx.fillStyle = stroke;
    ctx.fill();
  }

  function arrowMarker(x, y, theta, color, label) {
    const [sx, sy] = i2s(...w2i(x, y));
    ctx.save();
    ctx.translate(sx, sy);
    ctx.fillStyle = color;
    ctx.strokeStyle = '#fff';
    ctx.lineWidth = 2;
    if (isNum(theta)) {
      ctx.rotate(headingI(theta));
      ctx.beginPath();
      ctx.moveTo(13, 0);
      ctx.lineTo(-7, 8);
      ctx.lineTo(-3, 0);
      ctx.lineTo(-7, -8);
      ctx.closePath();
      ctx.stroke();
      ctx.fill();
    } else {
      ctx.beginPath();
      ctx.arc(0, 0, 7, 0, 2 * Math.PI);
      ctx.stroke();
      ctx.fill();
    }
    ctx.restore();
    textLabel(label, sx + 10, sy - 10, color);
  }

  function textLabel(text, x, y, color) {
    ctx.font = '12px system-ui, sans-serif';
    const w = ctx.measureText(text).width;
    ctx.fillStyle = 'rgba(255,255,255,.85)';
    ctx.fillRect(x - 2, y - 11, w + 4, 15);
    ctx.fillStyle = color;
    ctx.fillText(text, x, y);
  }

  function flagRing(x, y) {
    const [sx, sy] = i2s(...w2i(x, y));
    ctx.beginPath();
    ctx.arc(sx, sy, 13, 0, 2 * Math.PI);
    ctx.strokeStyle = COLORS.problem;
    ctx.lineWidth = 2.5;
    ctx.stroke();
  }

  function drawPoints() {
    const planKeys = S.plan && !S.stale ? S.plan.key_points || [] : null;
    S.keys.forEach((k, i) => {
      const [sx, sy] = i2s(...w2i(k.x, k.y));
      const result = planKeys ? planKeys[i] : null;
      const color = result ? COLORS[result.status] || COLORS.key : COLORS.key;
      ctx.beginPath();
      ctx.rect(sx - 6, sy - 6, 12, 12);
      ctx.lineWidth = 2;
      ctx.strokeStyle = '#fff';
      ctx.stroke();
      ctx.fillStyle = color;
      if (result && result.status === 'removed') {
        ctx.strokeStyle = color;
        ctx.lineWidth = 3;
        ctx.stroke();
      } else {
        ctx.fill();
      }
      const label = result
        ? `${i + 1} ${result.status} ${fmt(result.deviation, 3)} m` : `${i + 1}`;
      textLabel(label, sx + 9, sy - 8, color);
      if (S.flagged.keys.has(i)) flagRing(k.x, k.y);
    });
    const first = S.traj && !S.stale ? S.traj : null;
    if (S.start) {
      const th = isNum(S.start.theta) ? S.start.theta : first ? first.theta[0] : null;
      arrowMarker(S.start.x, S.start.y, th, COLORS.start, 'start');
      if (S.flagged.start) flagRing(S.start.x, S.start.y);
    }
    if (S.goal) {
      const n = first ? first.n - 1 : 0;
      const th = isNum(S.goal.theta) ? S.goal.theta : first ? first.theta[n] : null;
      arrowMarker(S.goal.x, S.goal.y, th, COLORS.goal, 'goal');
      if (S.flagged.goal) flagRing(S.goal.x, S.goal.y);
    }
  }

  function drawPlaces() {
    for (const p of S.places) {
      const [sx, sy] = i2s(...w2i(p.x, p.y));
      if (isNum(p.radius) && p.radius > 0) {
        const r = (p.radius / S.map.resolution) * S.view.scale;
        ctx.beginPath();
        ctx.arc(sx, sy, r, 0, 2 * Math.PI);
        ctx.setLineDash([5, 4]);
        ctx.strokeStyle = COLORS.problem;
        ctx.lineWidth = 1.5;
        ctx.stroke();
        ctx.setLineDash([]);
      }
      ctx.beginPath();
      ctx.moveTo(sx - 9, sy - 9); ctx.lineTo(sx + 9, sy + 9);
      ctx.moveTo(sx + 9, sy - 9); ctx.lineTo(sx - 9, sy + 9);
      ctx.strokeStyle = '#fff';
      ctx.lineWidth = 6;
      ctx.stroke();
      ctx.strokeStyle = COLORS.problem;
      ctx.lineWidth = 3;
      ctx.stroke();
      textLabel(p.label, sx + 12, sy + 16, COLORS.problem);
    }
  }

  // ------------------------------------------------------------------ zones
  function drawZones(px) {
    for (const z of S.zonePaths) {
      ctx.fillStyle = z.style.fill;
      ctx.fill(z.path);
      ctx.strokeStyle = z.style.stroke;
      ctx.lineWidth = 1.5 * px;
      ctx.setLineDash(z.style.dash ? [5 * px, 4 * px] : []);
      ctx.stroke(z.path);
      ctx.setLineDash([]);
    }
  }

  function zoneLabel(zone) {
    const type = String(zone.zoneType || '?');
    if (type === 'SPEED_LIMIT' && isNum(zone.maximumSpeed)) return `${zone.zoneId} ≤ ${zone.maximumSpeed} m/s`;
    if (type === 'PENALTY' && isNum(zone.penaltyFactor)) return `${zone.zoneId} penalty ${zone.penaltyFactor}`;
    if (type === 'PRIORITY' && isNum(zone.priorityFactor)) return `${zone.zoneId} priority ${zone.priorityFactor}`;
    return `${zone.zoneId} ${type}`;
  }

  function drawZoneLabels() {
    for (const z of S.zonePaths) {
      const [sx, sy] = i2s(...w2i(...z.centre));
      const type = z.zone.zoneType;
      if ((type === 'DIRECTED' || type === 'BIDIRECTED') && isNum(z.zone.direction)) {
        ctx.save();
        ctx.translate(sx, sy);
        ctx.rotate(headingI(z.zone.direction));
        ctx.beginPath();
        ctx.moveTo(type === 'BIDIRECTED' ? -18 : -14, 0);
        ctx.lineTo(18, 0);
        ctx.moveTo(18, 0); ctx.lineTo(11, -5); ctx.moveTo(18, 0); ctx.lineTo(11, 5);
        if (type === 'BIDIRECTED') { ctx.moveTo(-18, 0); ctx.lineTo(-11, -5); ctx.moveTo(-18, 0); ctx.lineTo(-11, 5); }
        ctx.strokeStyle = z.style.stroke;
        ctx.lineWidth = 2;
        ctx.stroke();
        ctx.restore();
      }
      textLabel(zoneLabel(z.zone), sx + 6, sy + 16, z.style.stroke);
    }
  }

  /** Show a VDA 5050 zone set ({mapId, zoneSetId, zones: [{zoneId, zoneType, vertices}]}) on
   * the map, or none (null); returns how many zones are drawn (public: tests call it). */
  function showZones(zoneSet) {
    S.zoneSet = zoneSet && Array.isArray(zoneSet.zones) ? zoneSet : null;
    S.zonePaths = [];
    const list = $('zone-list');
    list.replaceChildren();
    for (const zone of S.zoneSet ? S.zoneSet.zones : []) {
      const vertices = (Array.isArray(zone.vertices) ? zone.vertices : [])
        .filter((p) => p && isNum(p.x) && isNum(p.y));
      if (vertices.length < 3 || !S.map) continue;
      const path = new Path2D();
      vertices.forEach((p, i) => {
        const [u, v] = w2i(p.x, p.y);
        if (i === 0) path.moveTo(u, v); else path.lineTo(u, v);
      });
      path.closePath();
      const cx = vertices.reduce((a, p) => a + p.x, 0) / vertices.length;
      const cy = vertices.reduce((a, p) => a + p.y, 0) / vertices.length;
      const style = ZONE_STYLES[zone.zoneType] || ZONE_STYLES.OTHER;
      S.zonePaths.push({ zone, path, style, centre: [cx, cy] });
      const li = document.createElement('li');
      li.dataset.zoneId = String(zone.zoneId);
      li.dataset.zoneType = String(zone.zoneType);
      li.dataset.vertices = String(vertices.length);
      const swatch = document.createElement('i');
      swatch.className = 'sw';
      swatch.style.background = style.fill;
      swatch.style.outline = `1px solid ${style.stroke}`;
      li.append(swatch, ` ${zoneLabel(zone)}`);
      list.append(li);
    }
    const set = S.zoneSet;
    $('zone-info').textContent = set
      ? `zone set ${set.zoneSetId || '–'} (site map ${set.mapId || '–'}): ${S.zonePaths.length} zones`
      : 'no zones on this map';
    canvas.dataset.zones = String(S.zonePaths.length);
    canvas.dataset.zoneTypes = S.zonePaths.map((z) => z.zone.zoneType).join(',');
    canvas.dataset.zoneSet = set ? String(set.zoneSetId || '') : '';
    scheduleDraw();
    return S.zonePaths.length;
  }

  /** The stored map's zone set; a 404 means the map has none. */
  async function loadZones(mapId, token) {
    canvas.dataset.zonesLoaded = 'false';
    let zoneSet = null;
    try {
      zoneSet = await (await api('GET', `v1/maps/${encodeURIComponent(mapId)}/zones`)).json();
    } catch (err) {
      if (!(err instanceof ProblemError && err.status === 404)) {
        if (token === S.mapToken) reportError(err, 'loading the zones');
      }
    }
    if (token !== S.mapToken) return;
    showZones(zoneSet);
    canvas.dataset.zonesLoaded = 'true';
  }

  // ------------------------------------------------------------------ map loading
  function canvasOf(width, height) {
    const c = document.createElement('canvas');
    c.width = width;
    c.height = height;
    return c;
  }

  async function imageCanvas(url) {
    const response = await api('GET', url);
    const blob = await response.blob();
    const bitmap = await createImageBitmap(blob);
    const c = canvasOf(bitmap.width, bitmap.height);
    c.getContext('2d').drawImage(bitmap, 0, 0);
    if (bitmap.close) bitmap.close();
    return c;
  }

  function setMap(info, mapCanvas) {
    S.map = info;
    S.mapCanvas = mapCanvas;
    S.inflCanvas = null;
    S.inflKey = '';
    canvas.dataset.mapId = info.map_id || '';
    canvas.dataset.mapSize = `${info.cols}x${info.rows}`;
    canvas.dataset.mapLoaded = mapCanvas ? 'true' : 'false';
    canvas.dataset.inflation = 'none';
    $('map-info').textContent = `${info.name || info.map_id || 'inline map'}: ${info.cols} × ${info.rows} cells, `
      + `${info.resolution} m/cell, origin (${fmt(info.origin.x)}, ${fmt(info.origin.y)}), `
      + `${fmt(info.cols * info.resolution, 1)} × ${fmt(info.rows * info.resolution, 1)} m`;
    fit();
  }

  /** A stored map by id: its metadata and image; the inflation image follows. */
  async function loadMap(mapId) {
    const token = ++S.mapToken;
    clearPlan();
    clearRoute();
    S.map = null;
    S.mapCanvas = null;
    canvas.dataset.mapLoaded = 'false';
    showZones(null);
    scheduleDraw();
    if (!mapId) return;
    setStatus('loading the map…', 'busy');
    try {
      const info = await (await api('GET', `v1/maps/${encodeURIComponent(mapId)}`)).json();
      const img = await imageCanvas(`v1/maps/${encodeURIComponent(mapId)}/image`);
      if (token !== S.mapToken) return;
      setMap(info, img);
      setStatus(`map ${info.name || info.map_id} loaded: click the start, key points and goal`);
      setTool('start');
      refreshInflation();
      await loadZones(mapId, token);
    } catch (err) {
      if (token !== S.mapToken) return;
      reportError(err, 'loading the map');
    }
  }

  function inflationQuery() {
    const radius = S.plan && S.request && !S.stale ? S.request.robot.radius : numberOf('robot-radius');
    if (!isNum(radius) || radius < 0) return null;
    const o = (S.request && S.plan && !S.stale && S.request.options) || {};
    const q = new URLSearchParams({ radius: String(radius) });
    if (isNum(o.inflation_radius)) q.set('inflation_radius', String(o.inflation_radius));
    if (isNum(o.cost_scaling)) q.set('cost_scaling', String(o.cost_scaling));
    if (o.unknown_is_free) q.set('unknown_is_free', 'true');
    return q;
  }

  let inflTimer = 0;
  function refreshInflation(delay = 0) {
    clearTimeout(inflTimer);
    inflTimer = setTimeout(async () => {
      if (!S.map || !S.map.map_id || !$('show-inflation').checked) { scheduleDraw(); return; }
      const q = inflationQuery();
      if (!q) return;
      const key = `${S.map.map_id}?${q}`;
      if (key === S.inflKey) return;
      S.inflKey = key;
      const token = S.mapToken;
      try {
        const c = await imageCanvas(`v1/maps/${encodeURIComponent(S.map.map_id)}/image?${q}`);
        if (token !== S.mapToken || key !== S.inflKey) return;
        S.inflCanvas = c;
        canvas.dataset.inflation = q.get('radius');
        scheduleDraw();
      } catch (err) {
        S.inflKey = '';
        reportError(err, 'drawing the inflation');
      }
    }, delay);
  }

  async function refreshMaps(select) {
    try {
      const list = await (await api('GET', 'v1/maps')).json();
      const sel = $('map-select');
      const current = select ?? sel.value;
      sel.replaceChildren(new Option(list.maps.length ? '(choose a map)' : '(no stored map: upload one)', ''));
      for (const m of list.maps) {
        const opt = new Option(`${m.name || m.map_id.slice(0, 12)} (${m.cols}×${m.rows}, ${m.resolution} m)`, m.map_id);
        sel.add(opt);
      }
      sel.value = list.maps.some((m) => m.map_id === current) ? current : '';
      sel.dataset.count = String(list.maps.length);
      return list.maps;
    } catch (err) {
      reportError(err, 'listing the maps');
      return [];
    }
  }

  async function upload(event) {
    event.preventDefault();
    const yamlFile = $('upload-yaml').files[0];
    const imageFile = $('upload-image').files[0];
    if (!yamlFile || !imageFile) {
      showProblem({ title: 'Choose both files', detail: 'A ROS map is a YAML file and the image it names (PGM or PNG): choose one of each.' });
      return;
    }
    const form = new FormData();
    form.append('yaml', yamlFile, yamlFile.name);
    form.append('image', imageFile, imageFile.name);
    const name = $('upload-name').value.trim();
    if (name) form.append('name', name);
    setStatus('uploading the map…', 'busy');
    try {
      const info = await (await api('POST', 'v1/maps', form)).json();
      hideProblem();
      $('upload').open = false;
      await refreshMaps(info.map_id);
      $('map-select').value = info.map_id;
      await loadMap(info.map_id);
    } catch (err) {
      reportError(err, 'uploading the map');
    }
  }

  /** An inline map of a stored plan's request, drawn on the client. */
  async function inlineMap(spec) {
    const origin = spec.origin || { x: 0, y: 0, yaw: 0 };
    if (Array.isArray(spec.rows)) {
      const rows = spec.rows.length;
      const cols = rows ? spec.rows[0].length : 0;
      const c = canvasOf(cols, rows);
      const g = c.getContext('2d');
      const img = g.createImageData(cols, rows);
      for (let r = 0; r < rows; r++) {
        const line = spec.rows[r];
        for (let k = 0; k < cols; k++) {
          const ch = line[k];
          const grey = ch === '.' ? 254 : ch === '?' ? 205 : 0;
          const o = 4 * (r * cols + k);
          img.data[o] = img.data[o + 1] = img.data[o + 2] = grey;
          img.data[o + 3] = 255;
        }
      }
      g.putImageData(img, 0, 0);
      return [{ name: spec.name || 'inline map', rows, cols, resolution: spec.resolution, origin }, c];
    }
    if (typeof spec.png_base64 === 'string') {
      const bytes = Uint8Array.from(atob(spec.png_base64), (ch) => ch.charCodeAt(0));
      const bitmap = await createImageBitmap(new Blob([bytes], { type: 'image/png' }));
      const c = canvasOf(bitmap.width, bitmap.height);
      c.getContext('2d').drawImage(bitmap, 0, 0);
      return [{ name: spec.name || 'inline image (drawn as sent)', rows: bitmap.height,
        cols: bitmap.width, resolution: spec.resolution, origin }, c];
    }
    throw new ProblemError({ title: 'Unknown map form', detail: 'the stored request has neither map_id, rows nor png_base64' });
  }

  // ------------------------------------------------------------------ route editing
  function setTool(tool) {
    S.tool = tool;
    for (const b of document.querySelectorAll('.tool')) {
      b.setAttribute('role', 'radio');
      b.setAttribute('aria-checked', String(b.dataset.tool === tool));
    }
    canvas.dataset.tool = tool;
  }

  function routeChanged() {
    if (S.plan) {
      S.stale = true;
      setStatus('the route changed: press Plan again');
    }
    S.flagged = { start: false, goal: false, keys: new Set() };
    updateRouteInfo();
    scheduleDraw();
  }

  function updateRouteInfo() {
    const p = (pt) => (pt ? `(${fmt(pt.x)}, ${fmt(pt.y)})` : '–');
    $('route-info').textContent = `start ${p(S.start)}, goal ${p(S.goal)}, ${S.keys.length} key point${S.keys.length === 1 ? '' : 's'}`;
    canvas.dataset.keyPoints = String(S.keys.length);
    canvas.dataset.start = S.start ? `${S.start.x},${S.start.y}` : '';
    canvas.dataset.goal = S.goal ? `${S.goal.x},${S.goal.y}` : '';
  }

  function place(x, y) {
    // Round to the millimetre: the request shows the numbers a person would type.
    x = Math.round(x * 1000) / 1000;
    y = Math.round(y * 1000) / 1000;
    if (S.tool === 'start') {
      S.start = { x, y, theta: numberOf('start-theta') };
      setTool(S.goal ? 'key' : 'goal');
    } else if (S.tool === 'goal') {
      S.goal = { x, y, theta: numberOf('goal-theta') };
    } else if (S.tool === 'key') {
      S.keys.push({ x, y });
    } else {
      return;
    }
    routeChanged();
  }

  function clearRoute() {
    S.start = null;
    S.goal = null;
    S.keys = [];
    S.places = [];
    canvas.dataset.problemPlaces = '0';
    updateRouteInfo();
  }

  // ------------------------------------------------------------------ pointer input
  let drag = null;
  canvas.addEventListener('pointerdown', (e) => {
    if (e.button !== 0) return;
    canvas.setPointerCapture(e.pointerId);
    drag = { x: e.clientX, y: e.clientY, tx: S.view.tx, ty: S.view.ty, moved: false };
  });
  canvas.addEventListener('pointermove', (e) => {
    const rect = canvas.getBoundingClientRect();
    if (S.map) {
      const [x, y] = i2w(...s2i(e.clientX - rect.left, e.clientY - rect.top));
      $('cursor').textContent = `x ${fmt(x)} m, y ${fmt(y)} m`;
    }
    if (!drag) return;
    const dx = e.clientX - drag.x;
    const dy = e.clientY - drag.y;
    if (!drag.moved && Math.hypot(dx, dy) < 4) return;
    drag.moved = true;
    canvas.classList.add('panning');
    S.view.tx = drag.tx + dx;
    S.view.ty = drag.ty + dy;
    scheduleDraw();
  });
  canvas.addEventListener('pointerup', (e) => {
    if (!drag) return;
    const wasDrag = drag.moved;
    drag = null;
    canvas.classList.remove('panning');
    if (wasDrag || !S.map || !S.mapCanvas) return;
    const rect = canvas.getBoundingClientRect();
    const [x, y] = i2w(...s2i(e.clientX - rect.left, e.clientY - rect.top));
    place(x, y);
  });
  canvas.addEventListener('pointercancel', () => { drag = null; canvas.classList.remove('panning'); });
  canvas.addEventListener('wheel', (e) => {
    e.preventDefault();
    const rect = canvas.getBoundingClientRect();
    const unit = e.deltaMode === 1 ? 16 : e.deltaMode === 2 ? 400 : 1;
    zoomAbout(e.clientX - rect.left, e.clientY - rect.top, Math.exp(-e.deltaY * unit * 0.0015));
  }, { passive: false });

  // ------------------------------------------------------------------ plan data
  /** numpy.gradient-free, honest finite differences: (y[i+1] - y[i]) / (t[i+1] - t[i]) at the
   * segment midpoints (what a limit on the rate between samples is checked against). */
  function differences(t, y) {
    const n = Math.max(0, t.length - 1);
    const tm = new Float64Array(n);
    const d = new Float64Array(n);
    for (let i = 0; i < n; i++) {
      const h = t[i + 1] - t[i];
      tm[i] = 0.5 * (t[i] + t[i + 1]);
      d[i] = h > 0 ? (y[i + 1] - y[i]) / h : 0;
    }
    return [tm, d];
  }

  function columns(samples, names) {
    const n = samples.length;
    const out = { n };
    for (const name of names) out[name] = new Float64Array(n);
    for (let i = 0; i < n; i++) {
      const s = samples[i];
      for (const name of names) out[name][i] = isNum(s[name]) ? s[name] : NaN;
    }
    return out;
  }

  function poseAt(d, t) {
    if (!d || d.n === 0) return null;
    const T = d.t;
    if (t <= T[0]) return { x: d.x[0], y: d.y[0], theta: d.theta[0] };
    const last = d.n - 1;
    if (t >= T[last]) return { x: d.x[last], y: d.y[last], theta: d.theta[last] };
    let lo = 0;
    let hi = last;
    while (hi - lo > 1) {
      const mid = (lo + hi) >> 1;
      if (T[mid] <= t) lo = mid; else hi = mid;
    }
    const f = (t - T[lo]) / (T[hi] - T[lo]);
    const lerp = (a) => a[lo] + f * (a[hi] - a[lo]);
    return { x: lerp(d.x), y: lerp(d.y), theta: lerp(d.theta) };
  }

  function speedColor(v) {
    const [lo, hi] = S.speedRange;
    const f = clamp(hi > lo ? (v - lo) / (hi - lo) : 0.5, 0, 1) * (VIRIDIS.length - 1);
    const i = Math.min(VIRIDIS.length - 2, Math.floor(f));
    const w = f - i;
    const c = VIRIDIS[i].map((a, k) => Math.round(a + w * (VIRIDIS[i + 1][k] - a)));
    return `rgb(${c[0]},${c[1]},${c[2]})`;
  }

  function footprintOf(robot) {
    const fp = robot && robot.footprint;
    const pts = Array.isArray(fp) ? fp : fp && Array.isArray(fp.points) ? fp.points : null;
    if (!pts || pts.length < 3) return null;
    const out = pts.map((p) => (Array.isArray(p) ? [p[0], p[1]] : [p.x, p.y]));
    return out.every(([a, b]) => isNum(a) && isNum(b)) ? out : null;
  }

  function polyline(points) {
    const p = new Path2D();
    points.forEach(([x, y], i) => {
      const [u, v] = w2i(x, y);
      if (i === 0) p.moveTo(u, v); else p.lineTo(u, v);
    });
    return p;
  }

  function limitsOf(req, plan) {
    const r = (req && req.robot) || {};
    const eff = (plan && plan.report && plan.report.limits) || {};
    const pick = (k) => (isNum(eff[k]) ? eff[k] : isNum(r[k]) ? r[k] : null);
    const rep = (plan && plan.report) || {};
    const vMin = pick('v_min');
    const omegaMax = pick('omega_max');
    return {
      v_min: vMin, v_max: pick('v_max'), omega_max: omegaMax,
      a_max: pick('a_max'), alpha_max: pick('alpha_max'),
      kappa_max: isNum(rep.kappa_max) ? rep.kappa_max
        : (isNum(omegaMax) && isNum(vMin) && vMin > 0 ? omegaMax / vMin : null),
    };
  }

  /** Show a PlanResponse for the PlanRequest that produced it (public: tests call it). */
  function showPlan(plan, request) {
    const t0 = performance.now();
    pause();
    S.plan = plan;
    S.request = request;
    S.stale = false;
    S.sim = null;
    S.track = null;
    const samples = (plan.trajectory && plan.trajectory.samples) || [];
    const d = columns(samples, ['t', 'x', 'y', 'theta', 'v', 'omega', 'kappa', 's']);
    S.traj = d;
    const robot = request.robot || {};
    S.footprint = footprintOf(robot);
    S.radius = isNum(robot.radius) ? robot.radius : 0;
    S.bodyReach = S.footprint
      ? Math.max(...S.footprint.map(([a, b]) => Math.hypot(a, b))) : S.radius;
    const lim = limitsOf(request, plan);
    S.limits = lim;

    let vlo = Infinity;
    let vhi = -Infinity;
    for (let i = 0; i < d.n; i++) { vlo = Math.min(vlo, d.v[i]); vhi = Math.max(vhi, d.v[i]); }
    if (isNum(lim.v_min)) vlo = Math.min(vlo, lim.v_min);
    if (isNum(lim.v_max)) vhi = Math.max(vhi, lim.v_max);
    S.speedRange = d.n ? [vlo, vhi] : [0, 1];

    // Paths in image coordinates, built once.
    const P = {};
    const grid = (plan.path && plan.path.grid) || [];
    const smoothed = (plan.path && plan.path.smoothed) || [];
    P.grid = grid.length ? polyline(grid) : null;
    const u = new Float64Array(d.n);
    const v = new Float64Array(d.n);
    for (let i = 0; i < d.n; i++) [u[i], v[i]] = w2i(d.x[i], d.y[i]);
    const halo = new Path2D();
    const bins = new Map();
    let prevBin = -1;
    for (let i = 0; i + 1 < d.n; i++) {
      if (i === 0) halo.moveTo(u[0], v[0]);
      halo.lineTo(u[i + 1], v[i + 1]);
      const [lo, hi] = S.speedRange;
      const mid = 0.5 * (d.v[i] + d.v[i + 1]);
      const b = Math.round(clamp(hi > lo ? (mid - lo) / (hi - lo) : 0.5, 0, 1) * (SPEED_BINS - 1));
      if (!bins.has(b)) bins.set(b, { color: speedColor(lo + (b / (SPEED_BINS - 1)) * (hi - lo)), path: new Path2D() });
      const path = bins.get(b).path;
      if (b !== prevBin) path.moveTo(u[i], v[i]);
      path.lineTo(u[i + 1], v[i + 1]);
      prevBin = b;
    }
    P.halo = d.n > 1 ? halo : null;
    P.speed = [...bins.values()];
    // Footprints at even time intervals (denser where the robot is slow).
    let footprints = 0;
    const T = d.n ? d.t[d.n - 1] - d.t[0] : 0;
    if (d.n > 1 && (S.footprint || S.radius > 0)) {
      const length = isNum(plan.report && plan.report.length) ? plan.report.length : 0;
      const count = clamp(Math.round(length / Math.max(3 * S.bodyReach, 1e-9)), 4, 40);
      const fps = new Path2D();
      for (let k = 0; k <= count; k++) {
        const pose = poseAt(d, d.t[0] + (k / count) * T);
        if (footprintPath(fps, pose.x, pose.y, pose.theta)) footprints += 1;
      }
      P.footprints = fps;
    }
    S.paths = P;

    // Route markers follow the request.
    S.start = { ...request.start };
    S.goal = { ...request.goal };
    S.keys = (request.key_points || []).map((k) => ({ x: k.x, y: k.y }));
    S.places = [];
    S.flagged = { start: false, goal: false, keys: new Set() };
    updateRouteInfo();

    canvas.dataset.planId = typeof plan.plan_id === 'string' ? plan.plan_id : '';
    canvas.dataset.pathPoints = String(d.n);
    canvas.dataset.smoothedPoints = String(smoothed.length);
    canvas.dataset.gridPoints = String(grid.length);
    canvas.dataset.footprints = String(footprints);
    canvas.dataset.trackedPoints = '0';
    canvas.dataset.keyStatus = (plan.key_points || []).map((k) => k.status).join(',');
    canvas.dataset.duration = String(T);

    // Charts.
    const [ta, a] = differences(d.t, d.v);
    const [tal, al] = differences(d.t, d.omega);
    const sym = (x, name) => (isNum(x) ? [{ value: x, label: `${name}` }, { value: -x, label: `−${name}` }] : []);
    CHARTS.get('v').set([{ name: 'plan', t: d.t, y: d.v }],
      [isNum(lim.v_min) && { value: lim.v_min, label: 'v_min' }, isNum(lim.v_max) && { value: lim.v_max, label: 'v_max' }].filter(Boolean));
    CHARTS.get('omega').set([{ name: 'plan', t: d.t, y: d.omega }], sym(lim.omega_max, 'ω_max'));
    CHARTS.get('kappa').set([{ name: 'plan', t: d.t, y: d.kappa }], sym(lim.kappa_max, 'κ_max'));
    CHARTS.get('a').set([{ name: 'plan', t: ta, y: a }], sym(lim.a_max, 'a_max'));
    CHARTS.get('alpha').set([{ name: 'plan', t: tal, y: al }], sym(lim.alpha_max, 'α_max'));
    CHARTS.get('error').set([], []);
    for (const chart of CHARTS.values()) chart.setRange(d.n ? d.t[0] : 0, d.n ? d.t[d.n - 1] : 1);

    showReport(plan);
    $('legend').hidden = false;
    $('legend-min').textContent = fmt(S.speedRange[0]);
    $('legend-max').textContent = fmt(S.speedRange[1]);
    $('legend-bar').style.background = `linear-gradient(to right, ${VIRIDIS.map((c) => `rgb(${c})`).join(',')})`;
    $('play-btn').disabled = d.n < 2;
    $('scrub').disabled = d.n < 2;
    $('replay-btn').disabled = d.n < 2;
    $('sim-metrics').textContent = '';
    setTime(d.n ? d.t[0] : 0);
    refreshInflation();
    draw();
    const ms = performance.now() - t0;
    canvas.dataset.planRenderMs = ms.toFixed(1);
    canvas.dataset.planShown = 'true';
    return ms;
  }

  function showReport(plan) {
    const rep = plan.report || {};
    const timing = rep.timing || {};
    $('result').hidden = false;
    $('report').textContent = `length ${fmt(rep.length)} m, duration ${fmt(rep.duration)} s, `
      + `max |κ| ${fmt(rep.max_abs_kappa)} of ${fmt(rep.kappa_max)} 1/m; timing ${timing.method || '–'} `
      + `(${timing.status || '–'}), total ${fmt(rep.stage_times && rep.stage_times.total, 3)} s`
      + (plan.plan_id ? `; plan_id ${plan.plan_id}` : '');
    const body = $('key-table').tBodies[0];
    body.replaceChildren();
    (plan.key_points || []).forEach((k, i) => {
      const tr = body.insertRow();
      tr.dataset.status = k.status;
      tr.dataset.deviation = String(k.deviation);
      tr.insertCell().textContent = String(i + 1);
      tr.insertCell().textContent = `${fmt(k.x)}, ${fmt(k.y)}`;
      const st = tr.insertCell();
      st.textContent = k.status;
      st.className = k.status;
      tr.insertCell().textContent = `${fmt(k.deviation, 3)} m`;
    });
    $('key-table').hidden = !(plan.key_points || []).length;
    const warnings = $('warnings');
    warnings.replaceChildren(...(rep.warnings || []).map((w) => {
      const li = document.createElement('li');
      li.textContent = w;
      return li;
    }));
  }

  function clearPlan() {
    pause();
    S.plan = null;
    S.request = null;
    S.sim = null;
    S.traj = null;
    S.track = null;
    S.paths = {};
    S.stale = false;
    $('result').hidden = true;
    $('legend').hidden = true;
    $('play-btn').disabled = true;
    $('scrub').disabled = true;
    $('replay-btn').disabled = true;
    $('sim-metrics').textContent = '';
    for (const [name, value] of Object.entries({ pathPoints: '0', gridPoints: '0', smoothedPoints: '0',
      footprints: '0', trackedPoints: '0', keyStatus: '', planShown: 'false' })) canvas.dataset[name] = value;
    for (const chart of CHARTS.values()) chart.set([], []);
    setTime(0);
  }

  // ------------------------------------------------------------------ requests
  function robotFromPage() {
    return {
      radius: numberOf('robot-radius'), v_min: numberOf('robot-v_min'), v_max: numberOf('robot-v_max'),
      omega_max: numberOf('robot-omega_max'), a_max: numberOf('robot-a_max'),
      alpha_max: numberOf('robot-alpha_max'),
    };
  }

  function buildRequest() {
    if (!S.map || !S.map.map_id) {
      throw new ProblemError({ title: 'No map', detail: 'Choose a stored map or upload one first.' });
    }
    if (!S.start || !S.goal) {
      throw new ProblemError({ title: 'Route incomplete', detail: 'Click a start and a goal on the map (the Start and Goal tools).' });
    }
    const options = { timing: $('opt-timing').value };
    const dt = numberOf('opt-sample_dt');
    if (dt !== null) options.sample_dt = dt;
    return {
      map: { map_id: S.map.map_id },
      start: { x: S.start.x, y: S.start.y, theta: numberOf('start-theta') },
      goal: { x: S.goal.x, y: S.goal.y, theta: numberOf('goal-theta') },
      key_points: S.keys.map((k) => ({ x: k.x, y: k.y })),
      robot: robotFromPage(),
      options,
    };
  }

  async function makePlan() {
    hideProblem();
    let request;
    try {
      request = buildRequest();
    } catch (err) {
      reportError(err, 'planning');
      return;
    }
    const btn = $('plan-btn');
    btn.disabled = true;
    setStatus('planning…', 'busy');
    try {
      const plan = await (await api('POST', 'v1/plans', request)).json();
      const ms = showPlan(plan, request);
      if (typeof plan.plan_id === 'string' && plan.plan_id) {
        // A stored plan (docs/api.md, reserved names): its link opens it again.
        window.history.replaceState(null, '', `viewer?plan=${encodeURIComponent(plan.plan_id)}`);
      }
      setStatus(`planned: ${fmt(plan.report && plan.report.duration)} s, ${plan.trajectory.samples.length} samples (drawn in ${ms.toFixed(0)} ms)`);
    } catch (err) {
      clearPlanKeepRoute();
      reportError(err, 'planning');
    } finally {
      btn.disabled = false;
    }
  }

  function clearPlanKeepRoute() {
    const keep = { start: S.start, goal: S.goal, keys: S.keys };
    clearPlan();
    Object.assign(S, keep);
    updateRouteInfo();
    scheduleDraw();
  }

  async function replay() {
    if (!S.plan || !S.traj) return;
    hideProblem();
    const samples = S.plan.trajectory.samples.map((s) => {
      const out = { t: s.t, x: s.x, y: s.y, theta: s.theta, v: s.v, omega: s.omega };
      if (isNum(s.kappa)) out.kappa = s.kappa;
      if (isNum(s.s)) out.s = s.s;
      return out;
    });
    const lim = S.limits || {};
    const disturbance = {};
    for (const k of ['position_noise', 'heading_noise', 'wheel_slip', 'control_period', 'terrain_amplitude']) {
      const value = numberOf(`dist-${k}`);
      if (value !== null) disturbance[k] = value;
    }
    const seed = numberOf('dist-seed');
    if (seed !== null) disturbance.seed = Math.round(seed);
    const T = S.traj.t[S.traj.n - 1] - S.traj.t[0];
    const dt = 0.01;
    const body = {
      trajectory: { samples },
      robot: { v_min: lim.v_min, v_max: lim.v_max, omega_max: lim.omega_max },
      dt,
      output_dt: Math.max(dt, Math.ceil((T / 3000) * 1000) / 1000),
      disturbance,
    };
    const btn = $('replay-btn');
    btn.disabled = true;
    setStatus('replaying with the tracking controller…', 'busy');
    try {
      const sim = await (await api('POST', 'v1/simulations', body)).json();
      showSimulation(sim);
      const m = sim.metrics || {};
      setStatus(`replayed: rms error ${fmt(m.rms_error, 3)} m, max ${fmt(m.max_error, 3)} m`);
    } catch (err) {
      reportError(err, 'replaying');
    } finally {
      btn.disabled = !S.plan;
    }
  }

  function showSimulation(sim) {
    S.sim = sim;
    const d = columns(sim.samples || [], ['t', 'x', 'y', 'theta', 'v', 'omega', 'error']);
    S.track = d;
    const pts = [];
    for (let i = 0; i < d.n; i++) pts.push([d.x[i], d.y[i]]);
    S.paths.tracked = d.n > 1 ? polyline(pts) : null;
    canvas.dataset.trackedPoints = String(d.n);
    CHARTS.get('error').set([{ name: 'tracked', t: d.t, y: d.error }], [{ value: 0.05, label: 'settled (0.05 m)' }]);
    CHARTS.get('v').addSeries({ name: 'tracked', t: d.t, y: d.v, color: COLORS.tracked });
    CHARTS.get('omega').addSeries({ name: 'tracked', t: d.t, y: d.omega, color: COLORS.tracked });
    const m = sim.metrics || {};
    $('sim-metrics').textContent = `rms ${fmt(m.rms_error, 3)} m, max ${fmt(m.max_error, 3)} m, final ${fmt(m.final_error, 3)} m, `
      + `settling ${isNum(m.settling_time) ? `${fmt(m.settling_time)} s` : 'never'}, saturated ${fmt(100 * (m.saturation_fraction || 0), 1)} %, `
      + `bound violations ${m.bound_violations ?? '–'}` + ((sim.warnings || []).length ? `; ${sim.warnings.join('; ')}` : '');
    $('sim-metrics').dataset.rms = String(m.rms_error);
    scheduleDraw();
  }

  // ------------------------------------------------------------------ problems
  function hideProblem() {
    $('problem').hidden = true;
    $('problem').dataset.type = '';
    S.places = [];
    S.flagged = { start: false, goal: false, keys: new Set() };
    canvas.dataset.problemPlaces = '0';
    scheduleDraw();
  }

  function reportError(err, what) {
    const doc = err instanceof ProblemError ? err.doc
      : { title: 'Unexpected error in the page', detail: String(err && err.message ? err.message : err) };
    setStatus(`${what} failed: ${doc.title || 'error'}`, 'error');
    showProblem(doc);
  }

  function pointOf(value) {
    if (Array.isArray(value) && value.length >= 2 && isNum(value[0]) && isNum(value[1])) return [value[0], value[1]];
    if (value && typeof value === 'object' && isNum(value.x) && isNum(value.y)) return [value.x, value.y];
    return null;
  }

  /** Where a problem happened: x, y extensions (with nearest_free as a distance or a point),
   * else coordinate pairs "(x, y)" in the detail; and which route points it names. */
  function problemPlaces(doc) {
    const places = [];
    const nearest = doc.nearest_free;
    if (isNum(doc.x) && isNum(doc.y)) {
      places.push({ x: doc.x, y: doc.y, label: doc.title || 'here', radius: isNum(nearest) ? nearest : null });
    }
    for (const key of ['nearest_free', 'nearest_free_point', 'nearest']) {
      const p = pointOf(doc[key]);
      if (p) places.push({ x: p[0], y: p[1], label: 'nearest free point' });
    }
    if (!places.length && typeof doc.detail === 'string') {
      const re = /\(\s*(-?\d+(?:\.\d+)?(?:e-?\d+)?)\s*,\s*(-?\d+(?:\.\d+)?(?:e-?\d+)?)\s*\)/gi;
      let m;
      const before = doc.detail;
      while ((m = re.exec(before)) !== null && places.length < 8) {
        // "(row, col) = (3, 4)" are cells, not metres
        if (/\(row, col\)\s*=\s*$/.test(before.slice(0, m.index))) continue;
        places.push({ x: Number(m[1]), y: Number(m[2]), label: `(${m[1]}, ${m[2]})` });
      }
    }
    const flagged = { start: false, goal: false, keys: new Set() };
    const fields = [doc.field, ...((doc.errors || []).map((e) => e && e.loc))].filter((f) => typeof f === 'string');
    for (const f of fields) {
      if (/^start\b/.test(f)) flagged.start = true;
      if (/^goal\b/.test(f)) flagged.goal = true;
      const k = /^key_points\[(\d+)\]/.exec(f);
      if (k) flagged.keys.add(Number(k[1]));
    }
    if (isNum(doc.index) && /key-point/.test(doc.type || '')) flagged.keys.add(doc.index);
    if (isNum(doc.leg)) { // leg i joins route point i and i + 1 (start, key points..., goal)
      const ends = [doc.leg, doc.leg + 1];
      const last = S.keys.length + 1;
      for (const e of ends) {
        if (e === 0) flagged.start = true;
        else if (e === last) flagged.goal = true;
        else flagged.keys.add(e - 1);
      }
    }
    return [places, flagged];
  }

  function showProblem(doc) {
    const box = $('problem');
    box.hidden = false;
    box.dataset.type = doc.type || '';
    box.dataset.status = String(doc.status ?? '');
    $('problem-title').textContent = doc.title || 'Error';
    $('problem-detail').textContent = doc.detail || '';
    const meta = [];
    if (doc.status) meta.push(`HTTP ${doc.status}`);
    if (doc.type) meta.push(doc.type);
    if (doc.field) meta.push(`field ${doc.field}`);
    $('problem-meta').textContent = meta.join(' · ');
    const [places, flagged] = problemPlaces(doc);
    S.places = S.map ? places : [];
    S.flagged = flagged;
    const list = $('problem-places');
    list.replaceChildren(...S.places.map((p) => {
      const li = document.createElement('li');
      li.textContent = `marked on the map: ${p.label} at (${fmt(p.x)}, ${fmt(p.y)})`
        + (isNum(p.radius) ? `, nearest free cell ${fmt(p.radius)} m away (dashed circle)` : '');
      return li;
    }));
    if (Array.isArray(doc.errors)) {
      for (const e of doc.errors.slice(0, 10)) {
        const li = document.createElement('li');
        li.textContent = `${e.loc}: ${e.msg}`;
        list.appendChild(li);
      }
    }
    canvas.dataset.problemPlaces = String(S.places.length);
    scheduleDraw();
  }

  // ------------------------------------------------------------------ time
  function duration() {
    return S.traj && S.traj.n ? [S.traj.t[0], S.traj.t[S.traj.n - 1]] : [0, 0];
  }

  function setTime(t) {
    const [t0, t1] = duration();
    S.t = clamp(t, t0, t1);
    const f = t1 > t0 ? (S.t - t0) / (t1 - t0) : 0;
    if (!S.scrubbing) $('scrub').value = String(Math.round(f * 1000));
    const pose = S.traj ? poseAt(S.traj, S.t) : null;
    let text = `t = ${S.t.toFixed(2)} s / ${t1.toFixed(2)} s`;
    if (pose && S.traj) {
      const i = indexAt(S.traj, S.t);
      text += `, v ${fmt(S.traj.v[i])} m/s, ω ${fmt(S.traj.omega[i])} rad/s`;
    }
    if (S.track) {
      const j = indexAt(S.track, S.t);
      text += `, error ${fmt(S.track.error[j], 3)} m`;
    }
    const el = $('time');
    el.textContent = text;
    el.dataset.t = S.t.toFixed(3);
    canvas.dataset.t = S.t.toFixed(3);
    for (const chart of CHARTS.values()) chart.cursor(S.t);
    scheduleDraw();
  }

  function indexAt(d, t) {
    let lo = 0;
    let hi = d.n - 1;
    while (hi - lo > 1) {
      const mid = (lo + hi) >> 1;
      if (d.t[mid] <= t) lo = mid; else hi = mid;
    }
    return lo;
  }

  function play() {
    if (!S.traj || S.traj.n < 2) return;
    const [t0, t1] = duration();
    if (S.t >= t1) setTime(t0);
    S.playing = true;
    S.lastNow = performance.now();
    $('play-btn').textContent = '❚❚ Pause';
    $('play-btn').dataset.playing = 'true';
    requestAnimationFrame(tick);
  }

  function pause() {
    S.playing = false;
    $('play-btn').textContent = '▶ Play';
    $('play-btn').dataset.playing = 'false';
  }

  function tick(now) {
    if (!S.playing) return;
    const rate = Number($('play-rate').value) || 1;
    const dt = Math.max(0, (now - S.lastNow) / 1000) * rate;
    S.lastNow = now;
    setTime(S.t + dt);
    if (S.t >= duration()[1]) { pause(); return; }
    requestAnimationFrame(tick);
  }

  // ------------------------------------------------------------------ charts
  class Chart {
    constructor(fig) {
      this.fig = fig;
      this.canvas = fig.querySelector('canvas');
      this.ctx = this.canvas.getContext('2d');
      this.series = [];
      this.limits = [];
      this.range = [0, 1];
      this.base = null;
      this.t = 0;
      this.canvas.addEventListener('pointerdown', (e) => this.seek(e, true));
      this.canvas.addEventListener('pointermove', (e) => { if (e.buttons & 1) this.seek(e, false); });
    }

    seek(e, capture) {
      if (!this.series.length || !S.traj) return;
      if (capture) this.canvas.setPointerCapture(e.pointerId);
      const rect = this.canvas.getBoundingClientRect();
      const [x0, x1] = this.plotX(rect.width);
      const f = clamp((e.clientX - rect.left - x0) / (x1 - x0), 0, 1);
      pause();
      setTime(this.range[0] + f * (this.range[1] - this.range[0]));
    }

    plotX(width) { return [44, width - 14]; }

    set(series, limits) {
      this.series = series;
      this.limits = limits;
      const fig = this.fig;
      fig.dataset.points = String(series.length ? series[0].t.length : 0);
      fig.dataset.lines = series.map((s) => s.name).join(',');
      fig.dataset.limits = limits.map((l) => l.value).join(',');
      fig.dataset.empty = String(!series.length);
      this.render();
    }

    addSeries(s) {
      this.series = this.series.filter((x) => x.name !== s.name).concat([s]);
      this.fig.dataset.lines = this.series.map((x) => x.name).join(',');
      this.render();
    }

    setRange(t0, t1) {
      this.range = t1 > t0 ? [t0, t1] : [t0, t0 + 1];
      this.render();
    }

    render() {
      const rect = this.canvas.getBoundingClientRect();
      const dpr = window.devicePixelRatio || 1;
      const W = Math.max(1, Math.round(rect.width * dpr));
      const H = Math.max(1, Math.round(rect.height * dpr));
      if (!this.base || this.base.width !== W || this.base.height !== H) this.base = canvasOf(W, H);
      if (this.canvas.width !== W || this.canvas.height !== H) { this.canvas.width = W; this.canvas.height = H; }
      const g = this.base.getContext('2d');
      g.setTransform(1, 0, 0, 1, 0, 0);
      g.clearRect(0, 0, W, H);
      g.setTransform(dpr, 0, 0, dpr, 0, 0);
      const w = rect.width;
      const h = rect.height;
      const [x0, x1] = this.plotX(w);
      const y0 = 6;
      const y1 = h - 16;
      let lo = Infinity;
      let hi = -Infinity;
      for (const s of this.series) {
        for (let i = 0; i < s.y.length; i++) {
          const v = s.y[i];
          if (Number.isFinite(v)) { if (v < lo) lo = v; if (v > hi) hi = v; }
        }
      }
      for (const l of this.limits) { lo = Math.min(lo, l.value); hi = Math.max(hi, l.value); }
      if (!Number.isFinite(lo)) { lo = -1; hi = 1; }
      if (hi - lo < 1e-9) { lo -= 0.5; hi += 0.5; }
      const pad = 0.06 * (hi - lo);
      lo -= pad;
      hi += pad;
      const [t0, t1] = this.range;
      const X = (t) => x0 + ((t - t0) / (t1 - t0)) * (x1 - x0);
      const Y = (v) => y1 - ((v - lo) / (hi - lo)) * (y1 - y0);
      this.X = X;
      this.y0 = y0;
      this.y1 = y1;
      // axes and ticks
      g.font = '10px system-ui, sans-serif';
      g.fillStyle = '#5b6475';
      g.strokeStyle = '#e3e6eb';
      g.lineWidth = 1;
      const yt = ticks(lo, hi, 4);
      for (const v of yt.values) {
        const y = Y(v);
        g.beginPath(); g.moveTo(x0, y); g.lineTo(x1, y); g.stroke();
        g.fillText(v.toFixed(yt.decimals), 2, y + 3);
      }
      const xt = ticks(t0, t1, 6);
      for (const t of xt.values) {
        const x = X(t);
        g.beginPath(); g.moveTo(x, y0); g.lineTo(x, y1); g.stroke();
        g.fillText(t.toFixed(xt.decimals), x - 6, h - 4);
      }
      if (lo < 0 && hi > 0) {
        g.strokeStyle = '#9aa1ad';
        g.beginPath(); g.moveTo(x0, Y(0)); g.lineTo(x1, Y(0)); g.stroke();
      }
      // limits
      g.strokeStyle = COLORS.limit;
      g.setLineDash([5, 3]);
      for (const l of this.limits) {
        const y = Y(l.value);
        g.beginPath(); g.moveTo(x0, y); g.lineTo(x1, y); g.stroke();
      }
      g.setLineDash([]);
      g.fillStyle = COLORS.limit;
      for (const l of this.limits) g.fillText(l.label, x1 - g.measureText(l.label).width - 2, Y(l.value) - 2);
      // series
      for (const s of this.series) {
        g.strokeStyle = s.color || '#1d2330';
        g.lineWidth = 1.4;
        g.beginPath();
        let pen = false;
        for (let i = 0; i < s.t.length; i++) {
          const v = s.y[i];
          if (!Number.isFinite(v)) { pen = false; continue; }
          const x = X(s.t[i]);
          const y = Y(v);
          if (pen) g.lineTo(x, y); else { g.moveTo(x, y); pen = true; }
        }
        g.stroke();
      }
      if (!this.series.length) {
        g.fillStyle = '#9aa1ad';
        g.fillText(this.fig.dataset.series === 'error' ? 'press Replay' : 'no plan yet', x0 + 8, y0 + 14);
      }
      this.fig.dataset.drawn = String(this.series.length > 0);
      this.cursor(this.t);
    }

    cursor(t) {
      this.t = t;
      if (!this.base) return;
      const c = this.ctx;
      c.setTransform(1, 0, 0, 1, 0, 0);
      c.clearRect(0, 0, this.canvas.width, this.canvas.height);
      c.drawImage(this.base, 0, 0);
      if (!this.series.length || !this.X) return;
      const dpr = window.devicePixelRatio || 1;
      c.setTransform(dpr, 0, 0, dpr, 0, 0);
      const x = this.X(t);
      c.strokeStyle = 'rgba(36,96,200,.8)';
      c.lineWidth = 1;
      c.beginPath(); c.moveTo(x, this.y0); c.lineTo(x, this.y1); c.stroke();
    }
  }

  /** About n round tick values in [lo, hi] and the decimals that print them. */
  function ticks(lo, hi, n) {
    const span = hi - lo;
    if (!(span > 0)) return { values: [], decimals: 0 };
    const raw = span / n;
    const mag = 10 ** Math.floor(Math.log10(raw));
    const step = [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= raw) || raw;
    const values = [];
    for (let k = Math.ceil(lo / step); k * step <= hi + 1e-12 && values.length < 50; k++) {
      values.push(k === 0 ? 0 : k * step);
    }
    return { values, decimals: Math.max(0, -Math.floor(Math.log10(step) + 1e-9)) };
  }

  const CHARTS = new Map([...document.querySelectorAll('.chart')].map((fig) => [fig.dataset.series, new Chart(fig)]));

  // ------------------------------------------------------------------ stored plans
  async function loadStoredPlan(planId) {
    const section = $('plan-source');
    const msg = $('plan-message');
    section.hidden = false;
    msg.dataset.state = 'busy';
    msg.textContent = `loading plan ${planId}…`;
    const base = `v1/plans/${encodeURIComponent(planId)}`;
    let plan;
    let request;
    try {
      [plan, request] = await Promise.all([
        api('GET', base).then((r) => r.json()),
        api('GET', `${base}/request`).then((r) => r.json()),
      ]);
    } catch (err) {
      const doc = err instanceof ProblemError ? err.doc : { title: String(err) };
      msg.dataset.state = 'error';
      if (err.status === 404) {
        msg.textContent = /plan-not-found$/.test(doc.type || '')
          ? `No stored plan has plan_id "${planId}" (${doc.detail || doc.title}). Make a plan on this page instead.`
          : `This server does not serve stored plans (GET /${base} answered 404 ${doc.title || ''}): `
            + 'plan_id links need a version that stores plans. Make a plan on this page instead.';
      } else {
        msg.textContent = `Could not load plan ${planId}: ${doc.title || 'error'}${doc.detail ? ` (${doc.detail})` : ''}`;
      }
      setStatus('the stored plan could not be loaded', 'error');
      return;
    }
    try {
      const spec = request.map || {};
      if (spec.map_id) {
        const mapId = spec.map_id;
        await refreshMaps(mapId);
        $('map-select').value = mapId;
        const info = await (await api('GET', `v1/maps/${encodeURIComponent(mapId)}`)).json();
        const img = await imageCanvas(`v1/maps/${encodeURIComponent(mapId)}/image`);
        setMap(info, img);
        await loadZones(mapId, S.mapToken);
      } else {
        const [info, img] = await inlineMap(spec);
        setMap(info, img);
        showZones(request.zones || null);
      }
      applyRequestToPage(request);
      showPlan(plan, request);
      msg.dataset.state = 'ok';
      msg.textContent = `plan ${planId}`;
      setStatus(`stored plan ${planId}: ${fmt(plan.report && plan.report.duration)} s`);
    } catch (err) {
      msg.dataset.state = 'error';
      msg.textContent = `plan ${planId} could not be shown`;
      reportError(err, 'showing the stored plan');
    }
  }

  function applyRequestToPage(request) {
    const r = request.robot || {};
    for (const k of ['radius', 'v_min', 'v_max', 'omega_max', 'a_max', 'alpha_max']) {
      $(`robot-${k}`).value = isNum(r[k]) ? String(r[k]) : '';
    }
    const o = request.options || {};
    if (o.timing) $('opt-timing').value = o.timing;
    if (isNum(o.sample_dt)) $('opt-sample_dt').value = String(o.sample_dt);
    $('start-theta').value = isNum(request.start && request.start.theta) ? String(request.start.theta) : '';
    $('goal-theta').value = isNum(request.goal && request.goal.theta) ? String(request.goal.theta) : '';
  }

  // ------------------------------------------------------------------ wiring
  $('map-select').addEventListener('change', (e) => {
    const id = e.target.value;
    window.history.replaceState(null, '', id ? `viewer?map=${encodeURIComponent(id)}` : 'viewer');
    loadMap(id);
  });
  $('map-refresh').addEventListener('click', () => refreshMaps());
  $('upload-form').addEventListener('submit', upload);
  for (const b of document.querySelectorAll('.tool')) b.addEventListener('click', () => setTool(b.dataset.tool));
  $('undo-key').addEventListener('click', () => { S.keys.pop(); routeChanged(); });
  $('clear-route').addEventListener('click', () => { clearRoute(); routeChanged(); });
  $('plan-btn').addEventListener('click', makePlan);
  $('replay-btn').addEventListener('click', replay);
  $('play-btn').addEventListener('click', () => (S.playing ? pause() : play()));
  $('scrub').addEventListener('input', (e) => {
    pause();
    const [t0, t1] = duration();
    S.scrubbing = true;
    setTime(t0 + (Number(e.target.value) / 1000) * (t1 - t0));
    S.scrubbing = false;
  });
  $('robot-radius').addEventListener('input', () => { if (!S.plan || S.stale) refreshInflation(400); });
  $('show-inflation').addEventListener('change', () => { refreshInflation(); scheduleDraw(); });
  $('show-zones').addEventListener('change', scheduleDraw);
  $('start-theta').addEventListener('change', () => { if (S.start) { S.start.theta = numberOf('start-theta'); routeChanged(); } });
  $('goal-theta').addEventListener('change', () => { if (S.goal) { S.goal.theta = numberOf('goal-theta'); routeChanged(); } });
  $('zoom-in').addEventListener('click', () => { const r = canvas.getBoundingClientRect(); zoomAbout(r.width / 2, r.height / 2, 1.5); });
  $('zoom-out').addEventListener('click', () => { const r = canvas.getBoundingClientRect(); zoomAbout(r.width / 2, r.height / 2, 1 / 1.5); });
  $('zoom-fit').addEventListener('click', fit);
  new ResizeObserver(resize).observe($('map-wrap'));
  new ResizeObserver(() => { for (const chart of CHARTS.values()) chart.render(); }).observe($('charts'));

  /** For tests and the console: the page's state and a few entry points. */
  window.trackplanViewer = {
    state: S, showPlan, showProblem, showZones, loadMap, setTime, play, pause, fit,
    /** viewport (client) coordinates of a world point on the map canvas */
    worldToClient(x, y) {
      const rect = canvas.getBoundingClientRect();
      const [sx, sy] = i2s(...w2i(x, y));
      return [rect.left + sx, rect.top + sy];
    },
    clientToWorld(cx, cy) {
      const rect = canvas.getBoundingClientRect();
      return i2w(...s2i(cx - rect.left, cy - rect.top));
    },
  };

  async function init() {
    setTool('start');
    resize();
    updateRouteInfo();
    clearPlan();
    const params = new URLSearchParams(window.location.search);
    const planId = params.get('plan');
    if (planId) {
      await loadStoredPlan(planId);
    } else {
      const maps = await refreshMaps();
      const wanted = params.get('map');
      const pick = wanted && maps.some((m) => m.map_id === wanted) ? wanted : maps.length === 1 ? maps[0].map_id : '';
      if (pick) {
        $('map-select').value = pick;
        await loadMap(pick);
      } else {
        setStatus(maps.length ? 'choose a map, then click the start, key points and goal' : 'upload a ROS map (YAML + image) to begin');
      }
    }
    document.body.dataset.ready = 'true';
  }

  document.addEventListener('keydown', (e) => {
    const tag = (e.target && e.target.tagName) || '';
    if (e.key === ' ' && !['INPUT', 'SELECT', 'TEXTAREA', 'BUTTON', 'SUMMARY'].includes(tag) && S.traj) {
      e.preventDefault();
      if (S.playing) pause(); else play();
    }
  });

  init().catch((err) => {
    reportError(err, 'starting the page');
    document.body.dataset.ready = 'true';
  });
})();
