# A sweep as a Kubernetes indexed Job: pod i of N runs shard i/N. All pods mount one
# ReadWriteMany volume holding the dataset directory (its file system must honour flock).
# A pod that is restarted reruns the same command and --resume picks up where it stopped.
#
#   kubectl apply -f docs/k8s-generate-job.yaml
apiVersion: batch/v1
kind: Job
metadata:
  name: motiondisco-generate
spec:
  completionMode: Indexed
  completions: 16
  parallelism: 16
  backoffLimitPerIndex: 3
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: generate
          image: motiondisco:latest   # an image with the release binary on PATH
          command: ["/bin/sh", "-c"]
          args:
            - >-
              motiondisco generate --config /config/benchmark.toml --out /data/motiondisco
              --resume --shard "${JOB_COMPLETION_INDEX}/16"
          env:
            - name: ANTHROPIC_API_KEY
              valueFrom:
                secretKeyRef: {name: llm-keys, key: anthropic, optional: true}
          resources:
            requests: {cpu: "8", memory: 16Gi}
          volumeMounts:
            - {name: data, mountPath: /data}
            - {name: config, mountPath: /config}
      volumes:
        - name: data
          persistentVolumeClaim: {claimName: motiondisco-data}
        - name: config
          configMap: {name: motiondisco-sweep}
