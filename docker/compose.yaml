# docker compose -f docker/compose.yaml up --build
# Two chihat-server replicas sharing one Redis (catalog, band store, single flight; --redis),
# behind nginx on http://localhost:8080 (WebSocket upgrades passed through). Each replica keeps
# its own local band cache in front of the shared store. The meshes in ../samples are read-only
# input; uploads, edits and deletes live in Redis, which appends every write to its file
# (appendfsync always: an acknowledged write survives a crash of the Redis container).
# Writing endpoints need the bearer token in docker/token.txt (create it first:
# head -c 24 /dev/urandom | base64 > docker/token.txt). docs/scaling.md, "Replicas".
x-replica: &replica
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: chihat:latest
  depends_on: [redis]
  secrets:
    - chihat_token
  # Every request reaches a replica from nginx's address: the per-IP rate limit is nginx's job.
  command: ["--token-file", "/run/secrets/chihat_token", "--redis", "redis://redis:6379/0", "--rate-limit", "0"]
  restart: unless-stopped
  stop_grace_period: 15s

services:
  redis:
    image: redis:7.0
    # Bands (with a TTL) are evicted under memory pressure, the catalog (without) never.
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "always", "--save", "",
              "--maxmemory", "2gb", "--maxmemory-policy", "volatile-lru"]
    volumes:
      - redis-data:/data
    restart: unless-stopped
  chihat-a:
    <<: *replica
    volumes:
      - ../samples:/models:ro
      - cache-a:/cache
  chihat-b:
    <<: *replica
    volumes:
      - ../samples:/models:ro
      - cache-b:/cache
  nginx:
    image: nginx:1.22
    depends_on: [chihat-a, chihat-b]
    ports:
      - "8080:80"
    environment:
      CHIHAT_UPSTREAMS: "server chihat-a:8080; server chihat-b:8080;"
      CHIHAT_LISTEN: "80"
      NGINX_ENVSUBST_FILTER: "^CHIHAT_"
    volumes:
      - ./nginx/chihat.conf.template:/etc/nginx/templates/default.conf.template:ro
    restart: unless-stopped
volumes:
  redis-data:
  cache-a:
  cache-b:
secrets:
  chihat_token:
    file: ./token.txt
