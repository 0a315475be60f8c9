# synth on Kubernetes: one Indexed Job renders a run of N samples as SHARDS shards, each pod
# rendering shard JOB_COMPLETION_INDEX into its own folder on a shared volume. A pod that is
# preempted or killed is retried and continues its shard with --resume; the result does not
# depend on retries, parallelism or node (for one rasteriser). Merge the shards afterwards with
# deploy/kubernetes/synth-merge-job.yaml. See docs/cluster.md.
#
# Edit: image, the shared volume, and the run settings in `env`.
apiVersion: batch/v1
kind: Job
metadata:
  name: synth-chair-1m
spec:
  completionMode: Indexed
  completions: 100          # = SHARDS
  parallelism: 25           # pods at a time
  backoffLimitPerIndex: 3   # retries per shard (Kubernetes >= 1.29)
  maxFailedIndexes: 0
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: synth
          # An image with the synth binary and a Vulkan or GL driver (CPU: Debian's
          # mesa-vulkan-drivers libvulkan1; GPU nodes: the vendor's driver).
          image: registry.example.org/synth:0.1.0
          env:
            - { name: N, value: "1000000" }
            - { name: SHARDS, value: "100" }
            - { name: SEED, value: "1" }
            - { name: CATEGORY, value: "chair" }
            - { name: ROOT, value: "/data/synth/chair-1m" }
            - { name: EXTRA_ARGS, value: "" }   # e.g. "--size 640x480 --scene /data/scene.toml"
            - { name: NODEVICE_SELECT, value: "1" }
          command: ["/bin/sh", "-c"]
          args:
            - |
              set -e
              out="$ROOT/shard-$(printf %04d "$JOB_COMPLETION_INDEX")"
              if [ -f "$out/manifest.json" ]; then
                exec synth generate --resume --out "$out" --quiet
              fi
              exec synth generate --category "$CATEGORY" --n "$N" --seed "$SEED" \
                --shard-from-env --shards "$SHARDS" --out "$out" --quiet $EXTRA_ARGS
          resources:
            requests: { cpu: "2", memory: "1Gi" }
            limits: { memory: "2Gi" }
          volumeMounts:
            - { name: data, mountPath: /data }
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: synth-data   # ReadWriteMany (NFS, CephFS, ...)
