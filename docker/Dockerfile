# odfdist services: one image, the service chosen by the command (see compose.yaml).
# BASE: an image with Python 3.11 and its venv module: python:3.11-slim by default, or one made
# from Debian packages by docker/base-from-debian.sh where no image registry is reachable.
# Wheels in docker/wheels (docker/wheels.sh makes them) are installed without an index, so the
# build needs no network; without them pip reaches the index as usual.
ARG BASE=python:3.11-slim
FROM ${BASE}

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PATH=/opt/venv/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin

WORKDIR /opt/odfdist
COPY pyproject.toml README.md ./
COPY src ./src
COPY services ./services
COPY docker/wheels /opt/wheels
RUN python3 -m venv /opt/venv \
    && if ls /opt/wheels/odfdist-*.whl >/dev/null 2>&1; then \
           pip install --no-compile --no-index --find-links /opt/wheels odfdist ; \
       else pip install --no-compile . ; fi \
    && rm -rf /opt/wheels \
    && useradd --create-home --uid 10001 odfdist

USER odfdist
WORKDIR /home/odfdist
# docs/bench/bench.json, when mounted here, is shown on the dashboard
ENTRYPOINT ["odfdist"]
CMD ["--help"]
