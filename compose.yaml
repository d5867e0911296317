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
#   open http://127.0.0.1:8765/                 # the live view (GRASPLING_VIEW_PORT), read-only
#   docker compose down -v
#
# Docker networks carry no multicast: nothing is scouted, every service names the router by its explicit
# endpoint tcp/router:7447 on the `bus` network. The router's port is published on the host's loopback
# only by default (GRASPLING_ROUTER_PORT, default 7447).
#
# The bus is secure (docs/security.md): every container joins as its own identity, with its own password,
# and the router lets each do only what the policy generated from the key table allows. The router
# listens on 0.0.0.0 inside its container, which `graspling router` refuses with an open config: so it
# runs secure rather than --insecure, also because the port may be published on a LAN address for a
# hardware bridge. Each container's config is a Docker secret mounted where the image's open file was
# (/etc/graspling/zenoh/client.json5 becomes that service's own identity). Make them once, before `up`:
#
#   graspling up --secure --only-secrets --compose --secrets deploy/secrets
#   (not as root: sudo chown 10001 <the files it names>; the image's user reads them)
#   graspling bus ls --zenoh-config deploy/secrets/observer.json5 --connect tcp/127.0.0.1:7447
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
    secrets:
      - {source: router, target: /etc/graspling/zenoh/router.json5}     # its policy and its password
      - {source: dictionary, target: /run/secrets/graspling-dictionary.txt}   # every identity's password

  icub-sim:
    <<: *service
    command: [run, icub-sim, --connect, "tcp/router:7447", --mode, client,
              --zenoh-config, /etc/graspling/zenoh/client.json5]
    secrets:
      - {source: icub-sim, target: /etc/graspling/zenoh/client.json5}

  kinect-sim:
    <<: *service
    command: [run, kinect-sim, --connect, "tcp/router:7447", --mode, client,
              --zenoh-config, /etc/graspling/zenoh/client.json5]
    secrets:
      - {source: kinect-sim, target: /etc/graspling/zenoh/client.json5}

  featurizer:
    <<: *service
    command: [run, featurizer, --connect, "tcp/router:7447", --mode, client,
              --zenoh-config, /etc/graspling/zenoh/client.json5]
    secrets:
      - {source: featurizer, target: /etc/graspling/zenoh/client.json5}

  learner:
    <<: *service
    command: [run, learner, --connect, "tcp/router:7447", --mode, client,
              --zenoh-config, /etc/graspling/zenoh/client.json5]
    secrets:
      - {source: learner, target: /etc/graspling/zenoh/client.json5}
    volumes:
      - "${GRASPLING_RUNS:-runs}:/runs"     # the trial store lives in the run folder

  caregiver-sim:
    <<: *service
    command: [run, caregiver-sim, --connect, "tcp/router:7447", --mode, client,
              --zenoh-config, /etc/graspling/zenoh/client.json5]
    secrets:
      - {source: caregiver-sim, target: /etc/graspling/zenoh/client.json5}

  # The live view (graspling view): a read-only page of the robots, as the observer identity, which may
  # read every publication and call only the rpcs that move nothing. Published on the host's loopback.
  view:
    <<: *service
    command: [view, --host, "0.0.0.0", --port, "8765", --connect, "tcp/router:7447", --mode, client,
              --zenoh-config, /etc/graspling/zenoh/client.json5]
    ports:
      - "${GRASPLING_VIEW_HOST_IP:-127.0.0.1}:${GRASPLING_VIEW_PORT:-8765}:8765"
    secrets:
      - {source: observer, target: /etc/graspling/zenoh/client.json5}   # it only reads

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
    secrets:
      - {source: controller, target: /etc/graspling/zenoh/client.json5}   # it commands the arm, appends trials
    volumes:
      - "${GRASPLING_RUNS:-runs}:/runs"     # runs/<run-id>/: journal, metrics.json, report.md, figures

networks:
  bus: {}

# Made by `graspling up --secure --only-secrets --compose --secrets deploy/secrets` (GRASPLING_SECRETS
# picks another folder); mode 0600, never committed (.gitignore) nor sent to a build (.dockerignore).
secrets:
  router: {file: "${GRASPLING_SECRETS:-./deploy/secrets}/router.json5"}
  dictionary: {file: "${GRASPLING_SECRETS:-./deploy/secrets}/dictionary.txt"}
  icub-sim: {file: "${GRASPLING_SECRETS:-./deploy/secrets}/icub-sim.json5"}
  kinect-sim: {file: "${GRASPLING_SECRETS:-./deploy/secrets}/kinect-sim.json5"}
  featurizer: {file: "${GRASPLING_SECRETS:-./deploy/secrets}/featurizer.json5"}
  learner: {file: "${GRASPLING_SECRETS:-./deploy/secrets}/learner.json5"}
  caregiver-sim: {file: "${GRASPLING_SECRETS:-./deploy/secrets}/caregiver-sim.json5"}
  controller: {file: "${GRASPLING_SECRETS:-./deploy/secrets}/controller.json5"}
  observer: {file: "${GRASPLING_SECRETS:-./deploy/secrets}/observer.json5"}

volumes:
  runs: {}
