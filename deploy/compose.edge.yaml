# An edge machine of a fleet over several machines (docs/deploy.md): its router, linked to
# the hub's, and as many agents as it should run. Used over compose.yaml:
#
#   docker compose -f compose.yaml -f deploy/compose.edge.yaml up --scale agent=K router agent
#
# FORESIGHT_HUB: the hub machine's address; FORESIGHT_HUB_ID: its router's id;
# FORESIGHT_ROUTER_ID: this router's id (docs/deploy.md).
services:
  router:
    command:
      - foresight.bus.router
      - --listen
      - tcp/0.0.0.0:7447
      - --lease-ms
      - "${FORESIGHT_LEASE_MS:-3000}"
      - --users
      - /run/secrets/users
      - --acl-run
      - "${FORESIGHT_RUN:-fleet}"
      - --id
      - "${FORESIGHT_ROUTER_ID:?this machine's router id}"
      - --connect
      - "tcp/${FORESIGHT_HUB:?the hub machine's address}:7447"
      - --connect-zid
      - "${FORESIGHT_HUB_ID:?the hub router's id}"
      - --auth-file                 # how this router logs in to the hub's
      - /run/secrets/router
    secrets: [users, router]
    networks: [swarm, hosts]

  agent:
    depends_on: !override           # the world runs on the hub: its join answers come over the link
      router:
        condition: service_healthy

secrets:
  router:
    file: ${FORESIGHT_SECRETS:-./secrets}/router

networks:
  hosts: {}                         # a plain bridge with a route out: to the hub's router
