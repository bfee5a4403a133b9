# One cbl batch run as a Kubernetes Indexed Job: pod I runs shard I (JOB_COMPLETION_INDEX,
# which `cbl batch run` reads itself). Set completions to the run's shard count
# (`cbl batch status RUN --json` | shards) and the run path in args; the run directory and the
# flights live on the shared volume.
#
# Exit codes of `cbl batch run` (the contract this policy relies on): 0 the shard is complete;
# 3 complete but some flights are bad input (their rows say why; a retry gives the same):
# the index fails at once; anything else is the machine's (a node, a disk, the runtime):
# retried up to backoffLimitPerIndex, continuing where it stopped. Disruptions (preemption,
# drain) do not count against the budget.
apiVersion: batch/v1
kind: Job
metadata:
  name: cbl-batch-v1-v2
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 4
  backoffLimitPerIndex: 3
  maxFailedIndexes: 8
  podFailurePolicy:
    rules:
      - action: FailIndex
        onExitCodes:
          containerName: cbl
          operator: In
          values: [3]
      - action: Ignore
        onPodConditions:
          - type: DisruptionTarget
            status: "True"
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: cbl
          image: cbl:latest
          command: ["cbl"]
          args: ["batch", "run", "/data/runs/v1-v2"]
          resources:
            requests:
              cpu: "1"
              memory: 1Gi
            limits:
              memory: 2Gi
          volumeMounts:
            - name: data
              mountPath: /data
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: cbl-flights
