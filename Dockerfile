# syntax=docker/dockerfile:1
# gaitplan HTTP planning service (gaitplan serve) for a robot's onboard computer.
# Multi-arch: every dependency has manylinux wheels for linux/amd64 and linux/arm64, except
# pycddlib-standalone (source only on PyPI), which the build stage compiles.
#   docker buildx build --platform linux/arm64 -t gaitplan:0.1.0 .
# The wheel's dependencies (pyproject.toml) include what the service needs beyond the planner:
# prometheus-client (/metrics), httpx (api.client) and distributed (a batch worker on a Dask cluster).
# API keys: mount a keys file and set GAITPLAN_API_KEYS_FILE to its path (README, "API keys").
ARG PYTHON_IMAGE=python:3.11-slim-bookworm

FROM ${PYTHON_IMAGE} AS build
# A C compiler, for pycddlib-standalone only; it stays in this stage.
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends gcc libc6-dev \
    && rm -rf /var/lib/apt/lists/*
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    VENV=/opt/gaitplan \
    DIST=/tmp/dist
WORKDIR /src
COPY pyproject.toml README.md ./
COPY planner ./planner
COPY api ./api
# install: begin (tests/test_api_docker.py runs these RUN lines as written, in a fresh virtual environment)
RUN python -m venv "$VENV" \
    && "$VENV/bin/pip" wheel --no-deps --wheel-dir "$DIST" . \
    && "$VENV/bin/pip" install --only-binary=:all: --no-binary=pycddlib-standalone "$DIST"/gaitplan-*.whl
# install: end

FROM ${PYTHON_IMAGE} AS runtime
ENV PATH=/opt/gaitplan/bin:$PATH \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    MPLCONFIGDIR=/tmp/matplotlib \
    GAITPLAN_HOST=0.0.0.0 \
    GAITPLAN_PORT=8000 \
    GAITPLAN_DB=/data/jobs.sqlite3
COPY --from=build /opt/gaitplan /opt/gaitplan
RUN mkdir -p /data && chown 10001:10001 /data
VOLUME ["/data"]
USER 10001:10001
WORKDIR /data
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=10s --start-period=90s --retries=3 CMD ["python", "-m", "api.healthcheck"]
ENTRYPOINT ["gaitplan", "serve"]
