# The sweep's driver as a Kubernetes Job: `segsim sweep` against the scheduler of
# daskcluster.yaml (its Service is segsim-scheduler), reading the sweep file from and
# writing the cases to the shared volume. Put the sweep file there first (README.md).
# If the driver's pod fails, the Job starts it again (backoffLimit): the sweep then skips
# the finished cases and resumes the others.
apiVersion: batch/v1
kind: Job
metadata:
  name: segsim-sweep
spec:
  backoffLimit: 2
  template:
    spec:
      restartPolicy: Never
      securityContext:
        runAsNonRoot: true
        runAsUser: 1000
        runAsGroup: 1000
        fsGroup: 1000
      containers:
        - name: sweep
          image: segsim:0.1.0
          imagePullPolicy: IfNotPresent
          args:
            - segsim
            - sweep
            - /data/sweeps/sweep.toml
            - --scheduler
            - tcp://segsim-scheduler:8786
            - --out
            - /data/runs/sweep
          resources:
            requests:
              cpu: "1"
              memory: 2Gi
            limits:
              cpu: "1"
              memory: 2Gi
          volumeMounts:
            - name: data
              mountPath: /data
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: segsim-data
