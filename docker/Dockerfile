# dampwatch container for a vehicle gateway.
#
# Build from the repository root (the build context must hold the whole repo):
#   docker build -f docker/Dockerfile -t dampwatch .
# Run with the host's network namespace so that SocketCAN's can0 is visible; bring can0
# up on the host first:  ip link set can0 up type can bitrate 500000
#   docker compose -f docker/compose.yaml up -d
# Secrets (MQTT credentials) come from the environment only, e.g. an env file; never bake
# them into the image.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# An unprivileged system user owns the only writable place: the store folder.
RUN groupadd --system --gid 10001 dampwatch \
 && useradd --system --uid 10001 --gid dampwatch --home-dir /var/lib/dampwatch \
        --shell /usr/sbin/nologin dampwatch \
 && mkdir -p /var/lib/dampwatch \
 && chown dampwatch:dampwatch /var/lib/dampwatch

# The repository copy stays in /opt/dampwatch: the config's relative paths (../dbc/...)
# resolve against the config file's own folder, config/.
WORKDIR /opt/dampwatch
COPY pyproject.toml README.md ./
COPY service ./service
COPY config ./config
COPY dbc ./dbc
RUN pip install .

ENV DAMPWATCH_HOME=/opt/dampwatch \
    DAMPWATCH_STORE__PATH=/var/lib/dampwatch/dampwatch.sqlite \
    DAMPWATCH_STORE__SYNCHRONOUS=full \
    DAMPWATCH_METRICS__ENABLED=true \
    DAMPWATCH_METRICS__HOST=127.0.0.1 \
    DAMPWATCH_METRICS__PORT=9108

USER dampwatch
VOLUME ["/var/lib/dampwatch"]
EXPOSE 9108
STOPSIGNAL SIGTERM

# Healthy while the metrics endpoint answers (the service opens it at start).
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:%s/metrics' % os.environ.get('DAMPWATCH_METRICS__PORT', '9108'), timeout=4)"]

CMD ["dampwatch", "run", "--config", "/opt/dampwatch/config/default.yaml"]
