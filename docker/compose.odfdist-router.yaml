# The router from the odfdist image (a Python Zenoh session in router mode) instead of
# eclipse/zenoh, for a machine that cannot pull that image:
#   docker compose -f docker/compose.yaml -f docker/compose.odfdist-router.yaml up --build
services:
  router:
    image: odfdist:latest
    build:
      context: ..
      dockerfile: docker/Dockerfile
      args:
        BASE: ${ODFDIST_BASE_IMAGE:-python:3.11-slim}
    entrypoint: ["odfdist"]
    command: ["router", "--zenoh-config", "/etc/zenoh/router.json5"]
