# The replicas behind one ClusterIP (port 80 -> the container's 8000). Only ready pods (readiness
# /readyz: warmed, not draining) receive traffic. Put an Ingress or a LoadBalancer in front of
# it for clients outside the cluster; their body limit must be at least TRACKPLAN_MAX_BODY_BYTES
# and their read timeout longer than TRACKPLAN_REQUEST_TIMEOUT (as deploy/nginx.conf does).
apiVersion: v1
kind: Service
metadata:
  name: trackplan
  labels:
    app.kubernetes.io/name: trackplan
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: trackplan
    app.kubernetes.io/component: api
  ports:
    - name: http
      port: 80
      targetPort: http
      protocol: TCP
