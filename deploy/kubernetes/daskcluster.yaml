# A Dask cluster for segsim sweeps, for the Dask Kubernetes operator
# (https://kubernetes.dask.org; install it first, README.md says how).
#
# One worker per pod; each pod has C cores (here C = 4): the worker runs C threads and
# holds the resource MPI_SLOTS=C, and the pod requests and is limited to C CPUs. A case of
# N ranks needs N slots, so N <= C: MPI runs within one pod only (mpiexec starts the ranks
# in the worker's pod; ranks in different pods are not provided). To change C, change all
# four numbers marked "C" together.
#
# Every pod mounts the ReadWriteMany volume of pvc.yaml at /data.
apiVersion: kubernetes.dask.org/v1
kind: DaskCluster
metadata:
  name: segsim
spec:
  worker:
    replicas: 2
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 1000
        runAsGroup: 1000
        fsGroup: 1000
      containers:
        - name: worker
          image: segsim:0.1.0          # the image of Dockerfile, pushed where the cluster pulls from
          imagePullPolicy: IfNotPresent
          # The operator sets DASK_SCHEDULER_ADDRESS (and DASK_WORKER_NAME) in this
          # container; `dask worker` without an address connects there.
          args:
            - dask
            - worker
            - --name
            - $(DASK_WORKER_NAME)
            - --nworkers
            - "1"
            - --nthreads
            - "4"                      # C
            - --resources
            - MPI_SLOTS=4              # C
            - --no-dashboard
          resources:
            requests:
              cpu: "4"                 # C
              memory: 8Gi
            limits:
              cpu: "4"                 # C
              memory: 8Gi              # the ranks count against it (the nanny's limit does not see them)
          volumeMounts:
            - name: data
              mountPath: /data
            - name: shm
              mountPath: /dev/shm
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: segsim-data
        # MPICH keeps the buffers between ranks of a pod in /dev/shm, which a container
        # otherwise gets at 64 MiB; this memory counts against the pod's limit.
        - name: shm
          emptyDir:
            medium: Memory
            sizeLimit: 1Gi
  scheduler:
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 1000
        runAsGroup: 1000
        fsGroup: 1000
      containers:
        - name: scheduler
          image: segsim:0.1.0
          imagePullPolicy: IfNotPresent
          args:
            - dask
            - scheduler
          ports:
            - name: tcp-comm
              containerPort: 8786
              protocol: TCP
            - name: http-dashboard
              containerPort: 8787
              protocol: TCP
          readinessProbe:
            tcpSocket:
              port: tcp-comm
            initialDelaySeconds: 5
            periodSeconds: 10
          livenessProbe:
            tcpSocket:
              port: tcp-comm
            initialDelaySeconds: 15
            periodSeconds: 20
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
    service:
      type: ClusterIP
      selector:
        dask.org/cluster-name: segsim
        dask.org/component: scheduler
      ports:
        - name: tcp-comm
          protocol: TCP
          port: 8786
          targetPort: tcp-comm
        - name: http-dashboard
          protocol: TCP
          port: 8787
          targetPort: http-dashboard
