# A PostgreSQL for a trial install: one pod, its data on a PersistentVolumeClaim (10 GiB from
# the cluster's default StorageClass). For production use a managed database or an operator
# (CloudNativePG, for one), with backups and a standby; then drop this file and
# postgres-service.yaml from kustomization.yaml and put its URL in the Secret.
#
# The password is the Secret's `postgres-password` (secret.example.yaml); the database and user
# are "trackplan", as in the Secret's `url`.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: trackplan-postgres
  labels:
    app.kubernetes.io/name: trackplan-postgres
    app.kubernetes.io/component: database
spec:
  serviceName: trackplan-postgres
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: trackplan-postgres
  template:
    metadata:
      labels:
        app.kubernetes.io/name: trackplan-postgres
        app.kubernetes.io/component: database
    spec:
      terminationGracePeriodSeconds: 60
      securityContext:
        runAsNonRoot: true
        runAsUser: 999  # the image's postgres user
        runAsGroup: 999
        fsGroup: 999
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: postgres
          image: postgres:15
          imagePullPolicy: IfNotPresent
          ports:
            - name: postgres
              containerPort: 5432
              protocol: TCP
          env:
            - name: POSTGRES_USER
              value: trackplan
            - name: POSTGRES_DB
              value: trackplan
            - name: POSTGRES_PASSWORD
              valueFrom:
                secretKeyRef:
                  name: trackplan-db
                  key: postgres-password
            # A subfolder: the volume's root may hold lost+found, which initdb refuses.
            - name: PGDATA
              value: /var/lib/postgresql/data/pgdata
          resources:
            requests:
              cpu: 500m
              memory: 1Gi
            limits:
              memory: 1Gi
          readinessProbe:
            exec:
              command: ["pg_isready", "-U", "trackplan", "-d", "trackplan", "-h", "127.0.0.1"]
            periodSeconds: 5
            timeoutSeconds: 3
          livenessProbe:
            exec:
              command: ["pg_isready", "-U", "trackplan", "-d", "trackplan", "-h", "127.0.0.1"]
            initialDelaySeconds: 30
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 6
          volumeMounts:
            - name: data
              mountPath: /var/lib/postgresql/data
          securityContext:
            allowPrivilegeEscalation: false
            capabilities:
              drop: ["ALL"]
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 10Gi
