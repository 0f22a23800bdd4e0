# The shared data directory: one volume that the scheduler, every worker and the sweep job
# mount at /data. Cases write their outputs there and the settled-bed cache is
# OUT/cache, so it must be ReadWriteMany: a storage class backed by NFS, CephFS, EFS,
# Azure Files, Filestore or the like (ask your cluster's administrators which one).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: segsim-data
spec:
  accessModes:
    - ReadWriteMany
  resources:
    requests:
      storage: 100Gi
  # storageClassName: nfs-client    # a class that provides ReadWriteMany
