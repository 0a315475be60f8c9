# Merges the shards written by synth-indexed-job.yaml into one dataset, byte-identical to a
# single run of the same settings. Run it once that job has completed.
apiVersion: batch/v1
kind: Job
metadata:
  name: synth-chair-1m-merge
spec:
  backoffLimit: 1
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: registry.example.org/synth:0.1.0
          command: ["/bin/sh", "-c"]
          # --link hard-links the sample files instead of copying them (same volume).
          args: ["synth merge --link --out /data/synth/chair-1m/merged /data/synth/chair-1m/shard-*"]
          volumeMounts:
            - { name: data, mountPath: /data }
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: synth-data
