# docker compose -f docker/compose.yaml up --build
# One instance with the demo meshes, published on 127.0.0.1:8080 only (DEFORMD_PUBLISH=0.0.0.0
# publishes it on every interface). Inside the container deformd binds 0.0.0.0, which it refuses
# without a token: give one, in the environment or in a token file (below).
#   export DEFORMD_TOKEN=$(openssl rand -hex 32)
#   docker compose -f docker/compose.yaml up --build
#   docker compose -f docker/compose.yaml logs deformd | grep editor:   (the editor's URL)
# Meshes, their edits and history are stored in the volume deformd-data (--data-dir
# /var/lib/deformd): a restart or a new container picks them up.
services:
  deformd:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    ports:
      - "${DEFORMD_PUBLISH:-127.0.0.1}:8080:8080"
    environment:
      # The edit token (a read-only one: DEFORMD_READ_TOKEN). Compose stops with this message
      # when it is not set.
      DEFORMD_TOKEN: ${DEFORMD_TOKEN:?set DEFORMD_TOKEN, e.g. export DEFORMD_TOKEN=$(openssl rand -hex 32)}
    # Extra flags after the built-in "serve --host 0.0.0.0 --port 8080", e.g. --mesh /data/x.obj.
    # With a token file instead of the variable: remove DEFORMD_TOKEN above, uncomment the
    # secrets below, and add "--token-file", "/run/secrets/deformd_tokens" here (lines
    # "edit TOKEN" / "read TOKEN"; `docker compose kill -s HUP deformd` re-reads it).
    command: ["--max-meshes", "32", "--idle-timeout", "300"]
    # secrets: [deformd_tokens]
    volumes:
      - deformd-data:/var/lib/deformd
    restart: unless-stopped
    stop_signal: SIGTERM
    stop_grace_period: 15s
# secrets:
#   deformd_tokens:
#     file: ./deformd_tokens
volumes:
  deformd-data:
