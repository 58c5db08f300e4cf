# Replace the value (base64 of the token), or create the Secret with
# kubectl create secret generic mbh-token --from-literal=token=...
apiVersion: v1
kind: Secret
metadata:
  name: mbh-token
  namespace: mbhyperneat
type: Opaque
stringData:
  token: change-me-to-a-long-random-token
