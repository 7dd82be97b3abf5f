# A Foresight fleet in containers: one Zenoh router, the world, an attached orchestrator and
# a scalable `agent` service (one robot per container).
#
#   FORESIGHT_ROBOTS=40 docker compose up --build --scale agent=40
#
# Every node is a Zenoh *client* of the router, with an explicit endpoint
# (tcp/router:7447) and multicast scouting off (foresight.bus.BusConfig turns it off for every
# session, in every mode; nothing here can turn it on). The `swarm` network is internal:
# no traffic leaves the compose network at run time. See docs/compose.md.
#
# tests/integration/test_compose_topology.py runs these very command lines (read from this
# file with the compose binary) as host processes on 127.0.0.1: edit them here only.

name: foresight

x-node: &node
  image: foresight:${FORESIGHT_IMAGE_TAG:-local}
  build:
    context: .
    args:
      FORESIGHT_REVISION: ${FORESIGHT_REVISION:-unknown}
  init: true                      # a tiny init as PID 1: signals reach python, zombies are reaped
  networks: [swarm]
  volumes:
    - runs:/runs
  stop_grace_period: 15s          # a Zenoh session's close can take ~10 s under churn

services:
  router:
    <<: *node
    command:
      - foresight.bus.router
      - --listen
      - tcp/0.0.0.0:7447
      - --lease-ms
      - "${FORESIGHT_LEASE_MS:-3000}"
      - --users                     # only these users connect; each may do what its role may
      - /run/secrets/users
      - --acl-run
      - "${FORESIGHT_RUN:-fleet}"
    secrets: [users]
    healthcheck:
      # the router accepts TCP on 7447 once it listens (it prints READY at the same time)
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', 7447), 2).close()"]
      interval: 2s
      timeout: 5s
      retries: 30
      start_period: 60s

  orchestrator:
    <<: *node
    command:
      - orchestrator
      - attach
      - --run
      - "${FORESIGHT_RUN:-fleet}"
      - --mode
      - client
      - --connect
      - tcp/router:7447
      - --lease-ms
      - "${FORESIGHT_LEASE_MS:-3000}"
      - --out
      - /runs
      - --config-json
      - /etc/foresight/run.json
      - --world-dir
      - /runs/${FORESIGHT_RUN:-fleet}/world
      - --ready-file
      - /tmp/foresight-attach.ready
      - --timeout
      - "${FORESIGHT_ATTACH_TIMEOUT:-0}"
      - --auth-file
      - /run/secrets/orchestrator
    secrets: [orchestrator]
    configs:
      - source: run_config
        target: /etc/foresight/run.json
    depends_on:
      router:
        condition: service_healthy
    healthcheck:
      # the ready file appears once attach has subscribed to ticks, events and liveliness
      test: ["CMD", "test", "-f", "/tmp/foresight-attach.ready"]
      interval: 2s
      timeout: 5s
      retries: 30
      start_period: 60s

  world:
    <<: *node
    command:
      - world
      - --run
      - "${FORESIGHT_RUN:-fleet}"
      - --mode
      - client
      - --connect
      - tcp/router:7447
      - --lease-ms
      - "${FORESIGHT_LEASE_MS:-3000}"
      - --config-json
      - /etc/foresight/run.json
      - --out
      - /runs/${FORESIGHT_RUN:-fleet}/world
      - --startup-timeout
      - "${FORESIGHT_STARTUP_TIMEOUT:-300}"
      - --move-deadline
      - "${FORESIGHT_MOVE_DEADLINE:-}"    # unset: the world's default (foresight/core/nodeopts.py)
      - --pose-deadline
      - "${FORESIGHT_POSE_DEADLINE:-}"
      - --auth-file
      - /run/secrets/world
    secrets: [world]
    configs:
      - source: run_config
        target: /etc/foresight/run.json
    depends_on:
      router:
        condition: service_healthy
      orchestrator:                 # so that no tick or event is published before it listens
        condition: service_healthy

  agent:
    <<: *node
    # no --id: every agent asks the world for one (docs/protocol.md, "Joining")
    command:
      - agent
      - --run
      - "${FORESIGHT_RUN:-fleet}"
      - --mode
      - client
      - --connect
      - tcp/router:7447
      - --lease-ms
      - "${FORESIGHT_LEASE_MS:-3000}"
      - --join-timeout
      - "${FORESIGHT_JOIN_TIMEOUT:-300}"
      - --stats-dir
      - /runs/${FORESIGHT_RUN:-fleet}/agents
      # a pool: the joiner, to ask for an id, and robot-0 .. robot-(P-1): it then logs in as
      # the robot the world named (docs/compose.md, "Credentials")
      - --auth-file
      - /run/secrets/agents
    secrets: [agents]
    deploy:
      replicas: ${FORESIGHT_ROBOTS:-40}   # `--scale agent=N` overrides
    depends_on:
      router:
        condition: service_healthy
      world:
        condition: service_started

configs:
  # the world's run parameters (the rest keep foresight.core.params' calibrated defaults); agents get
  # them from the world in their join reply
  run_config:
    content: |
      {"run": {"robots": ${FORESIGHT_ROBOTS:-40}, "method": "${FORESIGHT_METHOD:-pred}",
               "steps": ${FORESIGHT_STEPS:-500}, "seed": ${FORESIGHT_SEED:-0}, "runs": 1},
       "obstacles": {"count": ${FORESIGHT_OBSTACLES:-3}}}

secrets:
  # made before `up` by `foresight secrets --robots P --out secrets --uid 10001` (fresh
  # passwords; P robot credentials, at least the fleet's size): the router's user dictionary
  # and one file per service, mode 0600, owned by the image's user (outside Swarm, compose
  # mounts a file secret with the host file's owner and mode). Never in the image, never on
  # a command line.
  users:
    file: ${FORESIGHT_SECRETS:-./secrets}/users
  world:
    file: ${FORESIGHT_SECRETS:-./secrets}/world
  orchestrator:
    file: ${FORESIGHT_SECRETS:-./secrets}/orchestrator
  agents:
    file: ${FORESIGHT_SECRETS:-./secrets}/agents

networks:
  swarm:
    internal: true                  # no route out of the compose network at run time

volumes:
  runs:                             # runs/<run-id>/: summary.json, events.jsonl, provenance, world/, agents/
