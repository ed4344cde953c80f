# chihat server image: multi-stage on Debian 12.
#   build:   the same scripts/setup as CI, then a Release build installed to /opt/chihat
#   runtime: shared libraries only (scripts/setup --runtime), a non-root user, models and
#            cache as volumes, a health check on /healthz
# Build from the repository root:  docker build -f docker/Dockerfile -t chihat .
FROM debian:bookworm-slim AS build
COPY scripts/setup /src/scripts/setup
RUN /src/scripts/setup && rm -rf /var/lib/apt/lists/*
COPY . /src
RUN cmake -S /src -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release \
      -DCHIHAT_BUILD_TESTS=OFF -DCHIHAT_BUILD_BENCH=OFF \
 && cmake --build /build \
 && cmake --install /build --prefix /opt/chihat

FROM debian:bookworm-slim AS runtime
COPY scripts/setup /tmp/setup
RUN /tmp/setup --runtime && rm -rf /var/lib/apt/lists/* /tmp/setup \
 && useradd --system --uid 10001 --home-dir /var/lib/chihat --shell /usr/sbin/nologin chihat \
 && mkdir -p /models /cache && chown chihat:chihat /cache
COPY --from=build /opt/chihat /opt/chihat
COPY samples/ /models/
ENV PATH=/opt/chihat/bin:$PATH
USER chihat
EXPOSE 8080
VOLUME ["/models", "/cache"]
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s --retries=3 \
  CMD curl -fsS http://127.0.0.1:8080/healthz || exit 1
ENTRYPOINT ["chihat-server", "--models", "/models", "--cache-dir", "/cache", "--listen", "0.0.0.0", "--port", "8080"]
