# The distributed ODF on one docker host: a Zenoh router, the measurement source, two
# subsystem filters and the coordinator with its dashboard on port 8080.
#   ODFDIST_RUN_KEY=$(openssl rand -hex 32) docker compose -f docker/compose.yaml up --build
# Without an image registry: ODFDIST_BASE_IMAGE=$(docker/base-from-debian.sh), docker/wheels.sh,
# and -f docker/compose.odfdist-router.yaml for the router (README.md, "Docker").
# The run: ODFDIST_DURATION_S (600 s of data), ODFDIST_SPEED (1: real time; 0: as fast as it goes),
# the dashboard held ODFDIST_DASHBOARD_HOLD_S (3600 s) after the run on 127.0.0.1:ODFDIST_DASHBOARD_PORT.
# Every message is authenticated with ODFDIST_RUN_KEY (compose refuses to start without it).
# The router is reachable on the compose network only (no port published), and the
# dashboard on this host's 127.0.0.1:8080 only.  The services are Zenoh clients of the
# router (all traffic through it); for several hosts see README.md, "Across several hosts".
x-odfdist: &odfdist
  build:
    context: ..
    dockerfile: docker/Dockerfile
    args:
      BASE: ${ODFDIST_BASE_IMAGE:-python:3.11-slim}
  image: odfdist:latest
  depends_on: [router]
  environment: &env
    ODFDIST_ZENOH_CONNECT: ${ODFDIST_ZENOH_CONNECT:-tcp/router:7447}
    ODFDIST_ZENOH_MODE: client
    ODFDIST_RUN_ID: ${ODFDIST_RUN_ID:-docker}
    ODFDIST_RUN_KEY: ${ODFDIST_RUN_KEY:?set ODFDIST_RUN_KEY to the run's secret, e.g. $(openssl rand -hex 32)}
  restart: "no"

services:
  router:
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/etc/zenoh/router.json5"]
    volumes:
      - ./zenoh-router.json5:/etc/zenoh/router.json5:ro

  coordinator:
    <<: *odfdist
    command: ["coordinator", "--run-id", "${ODFDIST_RUN_ID:-docker}", "--scenario", "paper",
              "--duration-s", "${ODFDIST_DURATION_S:-600}", "--rate-hz", "10", "--mode", "fixed",
              "--dashboard", "8080", "--dashboard-host", "0.0.0.0",
              "--dashboard-hold-s", "${ODFDIST_DASHBOARD_HOLD_S:-3600}", "--ready-timeout-s", "120"]
    ports:
      - "127.0.0.1:${ODFDIST_DASHBOARD_PORT:-8080}:8080"

  source:
    <<: *odfdist
    command: ["source", "--run-id", "${ODFDIST_RUN_ID:-docker}", "--speed", "${ODFDIST_SPEED:-1}"]

  subsystem-1:
    <<: *odfdist
    command: ["subsystem", "--run-id", "${ODFDIST_RUN_ID:-docker}", "--index", "1"]

  subsystem-2:
    <<: *odfdist
    command: ["subsystem", "--run-id", "${ODFDIST_RUN_ID:-docker}", "--index", "2"]
