# The three build stages as Kubernetes Jobs over a shared volume (a ReadWriteMany claim named
# tessera-work holding the input under /data/input and the work folder; the tileset is written to
# /data/tilesets/site). Apply them one after another, each once the previous completed:
#   kubectl apply -f kubernetes.yaml -l stage=partition
#   kubectl wait --for=condition=complete job/tessera-partition --timeout=24h
#   kubectl apply -f kubernetes.yaml -l stage=subtrees
#   kubectl wait --for=condition=complete job/tessera-subtrees --timeout=72h
#   kubectl apply -f kubernetes.yaml -l stage=merge
# The subtrees Job is an Indexed Job: each pod gets JOB_COMPLETION_INDEX and takes that share of
# --shard-count (keep it equal to `completions`); a pod that fails is retried and skips the
# subtrees it finished. The image is any image with tessera-build on its PATH.
apiVersion: batch/v1
kind: Job
metadata:
  name: tessera-partition
  labels: {stage: partition}
spec:
  backoffLimit: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: partition
          image: tessera-build:latest
          args: [partition, /data/input, --work, /data/work/site, --memory-limit, 14G]
          resources: {requests: {cpu: "4", memory: 16Gi}, limits: {memory: 16Gi}}
          volumeMounts: [{name: data, mountPath: /data}]
      volumes: [{name: data, persistentVolumeClaim: {claimName: tessera-work}}]
---
apiVersion: batch/v1
kind: Job
metadata:
  name: tessera-subtrees
  labels: {stage: subtrees}
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimit: 16
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: subtrees
          image: tessera-build:latest
          args: [subtrees, --work, /data/work/site, --shard-count, "8", --memory-limit, 14G, -q]
          resources: {requests: {cpu: "16", memory: 16Gi}, limits: {memory: 16Gi}}
          volumeMounts: [{name: data, mountPath: /data}]
      volumes: [{name: data, persistentVolumeClaim: {claimName: tessera-work}}]
---
apiVersion: batch/v1
kind: Job
metadata:
  name: tessera-merge
  labels: {stage: merge}
spec:
  backoffLimit: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: tessera-build:latest
          args: [merge, --work, /data/work/site, -o, /data/tilesets/site, --memory-limit, 14G]
          resources: {requests: {cpu: "16", memory: 16Gi}, limits: {memory: 16Gi}}
          volumeMounts: [{name: data, mountPath: /data}]
      volumes: [{name: data, persistentVolumeClaim: {claimName: tessera-work}}]
