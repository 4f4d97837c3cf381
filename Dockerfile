# apu-servo: the dashboard, the API and the 3D scene on one port, behind nginx.
#   docker build -t apu-servo . && docker run -p 8000:8000 apu-servo   ->  http://localhost:8000/
# The steps are the README's (a venv, `pip install -e .`, `apu-servo serve`), split in two stages
# so that the image carries no build caches.

# ---- build: a virtual environment with the package and its dependencies ----------------------------
FROM python:3.11-slim AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /app
RUN python -m venv /opt/venv
ENV PATH=/opt/venv/bin:$PATH
# dependencies first (a layer that survives source edits), then the source itself
COPY pyproject.toml README.md ./
COPY model/__init__.py model/__init__.py
COPY server/__init__.py server/__init__.py
RUN pip install -e . && pip uninstall -y apu-servo
COPY model/ model/
COPY server/ server/
COPY validation/ validation/
COPY frontend_assets/ frontend_assets/
# editable, as in the README: the page's files stay next to the code at /app
# compile the model's fast path once, into the image (numba's cache next to the code), so that the
# first start serves at once
RUN pip install --no-deps -e . && python -c "import server.app; from model.system import warm_up; warm_up()"

# ---- run: the venv and the source, as a non-root user ---------------------------------------------
FROM python:3.11-slim
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    APU_SERVO_HOST=127.0.0.1 \
    APU_SERVO_PORT=8001 \
    APU_SERVO_DATA_DIR=/data \
    APU_SERVO_FORWARDED_ALLOW_IPS='["127.0.0.1"]'
# (nginx, on the same host, is the one proxy whose X-Forwarded-For the app believes)
# nginx, the reverse proxy in front of the app: header and body read timeouts, head and body size
# limits and a per-address connection limit at the network edge (docker/nginx.conf,
# docs/reliability.md "The reverse proxy")
RUN apt-get update \
    && apt-get install -y --no-install-recommends nginx \
    && rm -rf /var/lib/apt/lists/*
RUN groupadd --system --gid 10001 apu \
    && useradd --system --uid 10001 --gid apu --no-create-home --shell /usr/sbin/nologin apu \
    && mkdir -p /data && chown apu:apu /data
COPY --from=build /opt/venv /opt/venv
# owned by the runtime user so that numba can refresh its cache if the CPU differs from the build's
COPY --from=build --chown=10001:10001 /app /app
COPY docker/ /app/docker/
WORKDIR /app
USER 10001:10001
VOLUME ["/data"]
# nginx listens on all interfaces inside the container (8000) and passes requests to the app on
# 127.0.0.1:8001; viser stays on 127.0.0.1 and is reached only through the app (/viser/), so only
# 8000 is exposed. The health check goes through nginx, so it checks both.
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s --retries=3 \
    CMD ["python", "-c", "import sys, urllib.request; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=4).status == 200 else 1)"]
CMD ["/app/docker/entrypoint.sh"]
