# The distributed ODF on one docker host: a Zenoh router, the measurement source, two
# subsystem filters and the coordinator with its dashboard on port 8080.
#   ODFDIST_RUN_KEY=$(openssl rand -hex 32) docker compose -f docker/compose.yaml up --build
# Every message is authenticated with ODFDIST_RUN_KEY (compose refuses to start without it).
# The router is reachable on the compose network only (no port published), and the
# dashboard on this host's 127.0.0.1:8080 only.  The services are Zenoh clients of the
# router (all traffic through it); for several hosts see README.md, "Across several hosts".
x-odfdist: &odfdist
  build:
    context: ..
    dockerfile: docker/Dockerfile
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
              "--duration-s", "600", "--rate-hz", "10", "--mode", "fixed",
              "--dashboard", "8080", "--dashboard-host", "0.0.0.0", "--dashboard-hold-s", "3600",
              "--ready-timeout-s", "120"]
    ports:
      - "127.0.0.1:8080:8080"

  source:
    <<: *odfdist
    command: ["source", "--run-id", "${ODFDIST_RUN_ID:-docker}", "--speed", "1"]

  subsystem-1:
    <<: *odfdist
    command: ["subsystem", "--run-id", "${ODFDIST_RUN_ID:-docker}", "--index", "1"]

  subsystem-2:
    <<: *odfdist
    command: ["subsystem", "--run-id", "${ODFDIST_RUN_ID:-docker}", "--index", "2"]
