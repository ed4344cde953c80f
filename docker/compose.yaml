# docker compose -f docker/compose.yaml up --build
# Serves the meshes in ./models (the bundled samples when empty) on http://localhost:8080,
# with the coefficient cache in a named volume that survives restarts. Writing endpoints need
# the bearer token in docker/token.txt (create it first: head -c 24 /dev/urandom | base64 > docker/token.txt).
services:
  chihat:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: chihat:latest
    ports:
      - "8080:8080"
    volumes:
      - ../samples:/models:ro
      - chihat-cache:/cache
    secrets:
      - chihat_token
    command: ["--token-file", "/run/secrets/chihat_token"]
    restart: unless-stopped
    stop_grace_period: 15s
volumes:
  chihat-cache:
secrets:
  chihat_token:
    file: ./token.txt
