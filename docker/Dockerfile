# deformd in a container: built with the same set-up script and CMake steps as CI
# (scripts/setup.sh, then configure and build as scripts/test.sh does), run as a non-root user.
#   docker build -f docker/Dockerfile -t deformd .
#   docker run -e DEFORMD_TOKEN="$(openssl rand -hex 32)" -p 127.0.0.1:8080:8080 \
#     -v deformd-data:/var/lib/deformd deformd
# It binds 0.0.0.0 inside the container, which deformd refuses without a token (DEFORMD_TOKEN,
# DEFORMD_READ_TOKEN, or --token-file FILE after the image name); publish on 127.0.0.1 unless
# the port is meant for other machines. The log's "editor:" line has the URL with the token.
FROM debian:12

# scripts/setup.sh holds the package list; it runs apt-get itself (as root here, no sudo).
COPY scripts/ /src/scripts/
COPY tools/testdata/package.json tools/testdata/package-lock.json tools/testdata/bunny_to_off.js /src/tools/testdata/
COPY web_client/package.json web_client/package-lock.json* /src/web_client/
RUN /src/scripts/setup.sh && rm -rf /var/lib/apt/lists/*

COPY . /src
# Same as scripts/test.sh (Release, tests and benchmarks not needed in the image), plus the web
# client's build that scripts/run.sh does.
RUN /src/scripts/setup.sh \
 && cmake -S /src -B /opt/deformd-build -DCMAKE_BUILD_TYPE=Release -DDEFORMD_BUILD_TESTS=OFF -DDEFORMD_BUILD_BENCHMARKS=OFF \
 && cmake --build /opt/deformd-build -j "$(nproc)" --target deformd \
 && if [ -f /src/web_client/package.json ]; then (cd /src/web_client && npm run --silent build); fi

RUN useradd --system --create-home --uid 10001 deformd \
 && mkdir -p /var/lib/deformd && chown deformd /var/lib/deformd
USER deformd
WORKDIR /home/deformd
# Meshes, command logs and snapshots (--data-dir): keep them on a volume to survive the container.
VOLUME /var/lib/deformd

EXPOSE 8080
HEALTHCHECK --interval=30s --timeout=3s --start-period=10s --retries=3 \
  CMD ["bash", "-c", "exec 3<>/dev/tcp/127.0.0.1/8080 && printf 'GET /healthz HTTP/1.1\\r\\nHost: localhost\\r\\nConnection: close\\r\\n\\r\\n' >&3 && head -1 <&3 | grep -q ' 200 '"]
# Bound to all interfaces inside the container (so a token is required); the web client from
# /src/web_client/dist. /healthz needs no token.
ENTRYPOINT ["/opt/deformd-build/app/deformd", "serve", "--host", "0.0.0.0", "--port", "8080", "--data-dir", "/var/lib/deformd"]
