# Merges the shards written by bench-shards.yaml into /results/run1/merged and writes the report.
# Apply it once `kubectl wait --for=condition=complete job/bench-shards` returns.
apiVersion: batch/v1
kind: Job
metadata:
  name: bench-merge
  labels:
    app.kubernetes.io/name: bench
spec:
  backoffLimit: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: bench
    spec:
      restartPolicy: Never
      containers:
        - name: bench
          image: bench:latest
          command: ["sh", "-c"]
          args:
            - bench merge /results/run1/shard-* --out /results/run1/merged
          resources:
            requests:
              cpu: "1"
              memory: 4Gi
          volumeMounts:
            - name: results
              mountPath: /results
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: bench-results
