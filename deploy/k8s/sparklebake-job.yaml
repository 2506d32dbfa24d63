# A sharded bake as a Kubernetes Indexed Job: 16 pods each bake shard JOB_COMPLETION_INDEX of 16
# into a shared volume; run `sparklebake merge --out /work/out/car.exr /work/shards/s*.exr`
# afterwards (a second Job, or by hand). Shards are deterministic: a failed pod is retried alone
# and the merge still gives the bytes of a one-machine bake. Check: kubectl apply --dry-run=client -f
apiVersion: batch/v1
kind: Job
metadata:
  name: sparklebake-car
spec:
  completions: 16
  parallelism: 16
  completionMode: Indexed
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: bake
          image: registry.example/sparklebake:0.1
          command: ["sh", "-c", "sparklebake bake --quiet --scene /work/car.toml --shard ${JOB_COMPLETION_INDEX}/16 --out /work/shards/s${JOB_COMPLETION_INDEX}.exr"]
          resources:
            requests: {cpu: "2", memory: 4Gi}
          volumeMounts:
            - {name: work, mountPath: /work}
      volumes:
        - name: work
          persistentVolumeClaim: {claimName: bake-work}
