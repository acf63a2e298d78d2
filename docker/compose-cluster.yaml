# docker compose -f docker/compose-cluster.yaml up --build
# A deformd cluster (docs/SCALING.md): nginx in front, routing each request by a consistent hash
# of its mesh id (docker/nginx-cluster.conf, the template scripts/cluster.sh renders too), three
# instances sharing a PostgreSQL store, and PostgreSQL. Only nginx is published, on
# 127.0.0.1:8080 (DEFORMD_PUBLISH=0.0.0.0 publishes it on every interface, DEFORMD_CLUSTER_PORT
# changes the port). Inside their containers the instances bind 0.0.0.0, which deformd refuses
# without a token: give one (the same for all three).
#   export DEFORMD_TOKEN=$(openssl rand -hex 32)
#   export DEFORMD_PG_PASSWORD=$(openssl rand -hex 24)   (URL-safe; default "deformd")
#   docker compose -f docker/compose-cluster.yaml up --build
#   then browse http://127.0.0.1:8080/#token=$DEFORMD_TOKEN
# Meshes, their edits and history are in the volume deformd-pg (PostgreSQL's data); the
# instances keep nothing of their own. Under another name than localhost or an IP address, add
# "--allow-host", "NAME" to the instances' command (and --allow-origin for https:// pages).
x-deformd: &deformd
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: deformd:cluster
  environment:
    # The edit token (a read-only one: DEFORMD_READ_TOKEN). Compose stops with this message
    # when it is not set.
    DEFORMD_TOKEN: ${DEFORMD_TOKEN:?set DEFORMD_TOKEN, e.g. export DEFORMD_TOKEN=$(openssl rand -hex 32)}
  # Extra flags after the entrypoint's. Every client reaches an instance from nginx's address,
  # so the per-address connection limit is off (nginx is the place to limit clients).
  command: ["--max-meshes", "32", "--idle-timeout", "300", "--max-connections-per-address", "0"]
  depends_on:
    postgres:
      condition: service_healthy
  restart: unless-stopped
  # SIGTERM: the instance finishes its commands (each answered only once it is committed in
  # the store) and closes its connections; then the next owner takes its meshes.
  stop_signal: SIGTERM
  stop_grace_period: 15s

services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: deformd
      POSTGRES_PASSWORD: ${DEFORMD_PG_PASSWORD:-deformd}
      POSTGRES_DB: deformd
      POSTGRES_INITDB_ARGS: --data-checksums
    # fsync and synchronous_commit are on (PostgreSQL's defaults): a command is answered only
    # once its row is on stable storage. Not published: only the instances reach it.
    volumes:
      - deformd-pg:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "deformd", "-d", "deformd"]
      interval: 2s
      timeout: 3s
      retries: 30
    restart: unless-stopped
    stop_grace_period: 30s

  # The image's entrypoint passes --data-dir, which --store-url replaces: the instances have
  # their own. Each has its name in leases, logs, metrics and the X-Deformd-Instance header.
  d1:
    <<: *deformd
    entrypoint: ["/opt/deformd-build/app/deformd", "serve", "--host", "0.0.0.0", "--port", "8080",
                 "--store-url", "postgresql://deformd:${DEFORMD_PG_PASSWORD:-deformd}@postgres:5432/deformd",
                 "--instance-name", "d1"]
  d2:
    <<: *deformd
    entrypoint: ["/opt/deformd-build/app/deformd", "serve", "--host", "0.0.0.0", "--port", "8080",
                 "--store-url", "postgresql://deformd:${DEFORMD_PG_PASSWORD:-deformd}@postgres:5432/deformd",
                 "--instance-name", "d2"]
  d3:
    <<: *deformd
    entrypoint: ["/opt/deformd-build/app/deformd", "serve", "--host", "0.0.0.0", "--port", "8080",
                 "--store-url", "postgresql://deformd:${DEFORMD_PG_PASSWORD:-deformd}@postgres:5432/deformd",
                 "--instance-name", "d3"]

  nginx:
    image: nginx:1.28
    # The template rendered with the three services' names, as scripts/cluster.sh renders it
    # with loopback ports (comment lines are left as they are), logs to the container's output.
    # nginx resolves the names when it starts: recreating an instance (a new address) needs
    # `docker compose -f docker/compose-cluster.yaml restart nginx`; a restarted one keeps its
    # address.
    entrypoint:
      - /bin/sh
      - -c
      - |
        set -eu
        prefix=/tmp/deformd-nginx
        mkdir -p "$$prefix"
        servers=""
        for name in d1 d2 d3; do
          servers="$$servers server $$name:8080 max_fails=1 fail_timeout=5s;"
        done
        sed -e "/^[[:space:]]*#/!s|@LISTEN@|8080|g" \
            -e "/^[[:space:]]*#/!s|@PREFIX@|$$prefix|g" \
            -e "/^[[:space:]]*#/!s|@UPSTREAM_SERVERS@|$$servers|g" \
            /etc/deformd/nginx-cluster.conf >"$$prefix/nginx.conf"
        ln -sf /dev/stdout "$$prefix/access.log"
        ln -sf /dev/stderr "$$prefix/error.log"
        exec nginx -c "$$prefix/nginx.conf" -p "$$prefix/"
    volumes:
      - ./nginx-cluster.conf:/etc/deformd/nginx-cluster.conf:ro
    ports:
      - "${DEFORMD_PUBLISH:-127.0.0.1}:${DEFORMD_CLUSTER_PORT:-8080}:8080"
    # Started after the instances (their names must resolve); an instance that is not up yet
    # refuses connections and nginx sends its meshes to the next one meanwhile.
    depends_on:
      - d1
      - d2
      - d3
    restart: unless-stopped

volumes:
  deformd-pg:
