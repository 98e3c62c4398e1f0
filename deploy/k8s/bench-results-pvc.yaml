# Shared storage for the shards and the merged run: every pod mounts it (ReadWriteMany).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: bench-results
spec:
  accessModes: ["ReadWriteMany"]
  resources:
    requests:
      storage: 20Gi
