apiVersion: apps/v1
kind: Deployment
metadata:
  name: mbh-worker
  namespace: mbhyperneat
spec:
  replicas: 4
  selector:
    matchLabels:
      app: mbh-worker
  template:
    metadata:
      labels:
        app: mbh-worker
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
      # SIGTERM lets a worker finish its live leases before it exits.
      terminationGracePeriodSeconds: 120
      containers:
        - name: worker
          image: mbhyperneat:latest
          args:
            - worker
            - connect
            - http://mbh-master.mbhyperneat.svc:50051
            - --slots
            - "2"
            - --token-file
            - /etc/mbh/token
            - --log-format
            - json
          resources:
            requests:
              cpu: "2"
              memory: 256Mi
            limits:
              cpu: "2"
              memory: 1Gi
          volumeMounts:
            - name: token
              mountPath: /etc/mbh
              readOnly: true
      volumes:
        - name: token
          secret:
            secretName: mbh-token
