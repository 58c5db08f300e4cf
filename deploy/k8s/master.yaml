apiVersion: v1
kind: Service
metadata:
  name: mbh-master
  namespace: mbhyperneat
  labels:
    app: mbh-master
spec:
  selector:
    app: mbh-master
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: mbh-master
  namespace: mbhyperneat
spec:
  serviceName: mbh-master
  replicas: 1
  selector:
    matchLabels:
      app: mbh-master
  template:
    metadata:
      labels:
        app: mbh-master
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        fsGroup: 10001
      terminationGracePeriodSeconds: 60
      containers:
        - name: master
          image: mbhyperneat:latest
          args:
            - master
            - serve
            - --listen
            - 0.0.0.0:50051
            - --db
            - /data/mbh.sqlite
            - --token-file
            - /etc/mbh/token
            - --metrics
            - 0.0.0.0:9184
            - --live
            - 0.0.0.0:8080
            - --log-format
            - json
          ports:
            - name: grpc
              containerPort: 50051
            - name: metrics
              containerPort: 9184
            - name: live
              containerPort: 8080
          readinessProbe:
            grpc:
              port: 50051
            periodSeconds: 5
          livenessProbe:
            grpc:
              port: 50051
            initialDelaySeconds: 10
            periodSeconds: 10
            failureThreshold: 6
          resources:
            requests:
              cpu: "1"
              memory: 2Gi
            limits:
              memory: 8Gi
          volumeMounts:
            - name: data
              mountPath: /data
            - name: token
              mountPath: /etc/mbh
              readOnly: true
      volumes:
        - name: token
          secret:
            secretName: mbh-token
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 20Gi
