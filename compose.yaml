# graspling under Docker Compose: a zenoh router and one container per always-on service, all from the
# one image of deploy/Dockerfile (the command picks the process). docs/deploy.md tells how to run it.
# The services are those of the process table, shared/services.py; this file is written by hand, and
# tests/deploy/test_compose_matches_process_table.py fails when the two drift apart.
#
#   deploy/build-image.sh                      # builds graspling:latest (works without an image registry)
#   docker compose up -d                       # router + the five services
#   graspling bus ls --connect tcp/127.0.0.1:7447
#   docker compose --profile experiment run --rm experiment     # one quick experiment, in a fresh
#                                                               # /runs/quick-<date>-<time>/
#   docker compose down -v
#
# Docker networks carry no multicast: nothing is scouted, every service names the router by its explicit
# endpoint tcp/router:7447 on the `bus` network. The router's port is published on the host's loopback
# only by default (GRASPLING_ROUTER_PORT, default 7447), so host tools can join the bus and nothing
# else can.
#
# Written to the Compose Specification for `docker compose` (v2); tested here with Debian's `docker-compose`
# 1.29, which reads it as it is (no v2 plugin was at hand to run it with).

x-graspling: &graspling
  image: ${GRASPLING_IMAGE:-graspling:latest}
  init: true                      # a real PID 1 forwards SIGTERM and reaps children
  restart: unless-stopped         # a crashed service comes back and rejoins the bus (docker kill and
                                  # docker stop are manual stops, which this does not undo)
  stop_grace_period: 5s           # services leave within 2 s of SIGTERM (the runner's watchdog)
  networks: [bus]
  environment:
    GRASPLING_NAMESPACE: ${GRASPLING_NAMESPACE:-graspling}   # graspling/sim2 for a second robot
    GRASPLING_LOG_FORMAT: ${GRASPLING_LOG_FORMAT:-text}      # json for a log collector

x-service: &service
  <<: *graspling
  depends_on: [router]            # start order only: a service retries until the router listens

services:
  router:
    <<: *graspling
    command: [router, --listen, "tcp/0.0.0.0:7447",
              --zenoh-config, /etc/graspling/zenoh/router.json5]
    ports:
      # GRASPLING_ROUTER_HOST_IP=<this host's LAN address> lets a hardware bridge on another machine join.
      - "${GRASPLING_ROUTER_HOST_IP:-127.0.0.1}:${GRASPLING_ROUTER_PORT:-7447}:7447"

  icub-sim:
    <<: *service
    command: [run, icub-sim, --connect, "tcp/router:7447", --mode, client,
              --zenoh-config, /etc/graspling/zenoh/client.json5]

  kinect-sim:
    <<: *service
    command: [run, kinect-sim, --connect, "tcp/router:7447", --mode, client,
              --zenoh-config, /etc/graspling/zenoh/client.json5]

  featurizer:
    <<: *service
    command: [run, featurizer, --connect, "tcp/router:7447", --mode, client,
              --zenoh-config, /etc/graspling/zenoh/client.json5]

  learner:
    <<: *service
    command: [run, learner, --connect, "tcp/router:7447", --mode, client,
              --zenoh-config, /etc/graspling/zenoh/client.json5]
    volumes:
      - "${GRASPLING_RUNS:-runs}:/runs"     # the trial store lives in the run folder

  caregiver-sim:
    <<: *service
    command: [run, caregiver-sim, --connect, "tcp/router:7447", --mode, client,
              --zenoh-config, /etc/graspling/zenoh/client.json5]

  # One experiment, then the container exits: `docker compose --profile experiment run --rm experiment`.
  # graspling-wait holds it until every service's liveliness token is on the bus (compose only orders
  # the starts), and --use-running keeps it from starting services of its own beside these. Each run
  # gets a fresh folder, runs/quick-<date>-<time> (the image's runs/ is /runs); GRASPLING_RUN_ID=NAME
  # picks /runs/NAME instead (graspling-wait adds --out), which a second run with it would refuse.
  experiment:
    <<: *graspling
    profiles: [experiment]
    restart: "no"
    depends_on: [router, icub-sim, kinect-sim, featurizer, learner, caregiver-sim]
    entrypoint: [graspling-wait]
    command: [experiment, --connect, "tcp/router:7447", --config, quick, --use-running, --no-progress]
    environment:
      GRASPLING_NAMESPACE: ${GRASPLING_NAMESPACE:-graspling}
      GRASPLING_LOG_FORMAT: ${GRASPLING_LOG_FORMAT:-text}
      GRASPLING_CONNECT: "tcp/router:7447"
      GRASPLING_MODE: client
      GRASPLING_ZENOH_CONFIG: /etc/graspling/zenoh/client.json5
      GRASPLING_WAIT_FOR: icub-sim,kinect-sim,featurizer,learner,caregiver-sim
      GRASPLING_RUN_ID: ${GRASPLING_RUN_ID:-}      # empty: a fresh runs/<config>-<date>-<time>
    volumes:
      - "${GRASPLING_RUNS:-runs}:/runs"     # runs/<run-id>/: journal, metrics.json, report.md, figures

networks:
  bus: {}

volumes:
  runs: {}
