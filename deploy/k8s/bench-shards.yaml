# A bench run as a Kubernetes Indexed Job: pod i runs shard i of 8 (bench reads
# JOB_COMPLETION_INDEX) and writes to /results/run1/shard-i on a shared volume. A failed index
# is retried on its own (backoffLimitPerIndex) and resumes its finished work units.
apiVersion: batch/v1
kind: Job
metadata:
  name: bench-shards
  labels:
    app.kubernetes.io/name: bench
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimitPerIndex: 2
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
            - >-
              bench --threads 4 run --planners baselines --seeds 3 --scenes heldout
              --shards 8 --out /results/run1/shard-$JOB_COMPLETION_INDEX
          resources:
            requests:
              cpu: "4"
              memory: 8Gi
            limits:
              memory: 8Gi
          volumeMounts:
            - name: results
              mountPath: /results
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: bench-results
