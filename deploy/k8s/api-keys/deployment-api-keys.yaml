# A strategic-merge patch of deploy/k8s/deployment.yaml: containers, env, volumes and
# volumeMounts merge by name.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: trackplan
spec:
  template:
    spec:
      volumes:
        - name: api-keys
          secret:
            secretName: trackplan-api-keys
            defaultMode: 0440
      containers:
        - name: trackplan
          env:
            - name: TRACKPLAN_API_KEYS_FILE
              value: /etc/trackplan/api-keys/keys
          volumeMounts:
            - name: api-keys
              mountPath: /etc/trackplan/api-keys
              readOnly: true
