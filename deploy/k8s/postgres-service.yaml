# The trial PostgreSQL's stable name, trackplan-postgres:5432 (the Secret's `url` uses it);
# headless, as the StatefulSet's serviceName.
apiVersion: v1
kind: Service
metadata:
  name: trackplan-postgres
  labels:
    app.kubernetes.io/name: trackplan-postgres
    app.kubernetes.io/component: database
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: trackplan-postgres
  ports:
    - name: postgres
      port: 5432
      targetPort: postgres
      protocol: TCP
