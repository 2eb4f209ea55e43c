# odfdist services: one image, the service chosen by the command (see compose.yaml).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1

WORKDIR /opt/odfdist
COPY pyproject.toml README.md ./
COPY src ./src
COPY services ./services
RUN pip install --no-compile . \
    && useradd --create-home --uid 10001 odfdist

USER odfdist
WORKDIR /home/odfdist
# docs/bench/bench.json, when mounted here, is shown on the dashboard
ENTRYPOINT ["odfdist"]
CMD ["--help"]
