# docker compose -f docker/compose.yaml up --build
# One instance on port 8080 with the demo meshes. Meshes live in memory: several instances
# behind a proxy must route by mesh id (path /api/meshes/{id}/..., WebSocket /ws?mesh=ID).
services:
  deformd:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    ports:
      - "8080:8080"
    # Extra flags after the built-in "serve --host 0.0.0.0 --port 8080", e.g. --mesh /data/x.obj
    command: ["--max-meshes", "32", "--idle-timeout", "300"]
    restart: unless-stopped
    stop_signal: SIGTERM
    stop_grace_period: 15s
