# The hub machine of a fleet over several machines (docs/deploy.md): its router (which the
# other machines' routers connect to), the orchestrator and the world. Used over compose.yaml:
#
#   docker compose -f compose.yaml -f deploy/compose.hub.yaml up router orchestrator world
#
# FORESIGHT_ROUTER_ID: this router's Zenoh id; FORESIGHT_EDGE_IDS_1/2: the ids of the other
# machines' routers (hex, made once per fleet; docs/deploy.md). One --accept-zid per edge
# machine: add a pair of lines for a third.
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
      - --accept-zid
      - "${FORESIGHT_EDGE_ID_1:?the first edge machine's router id}"
      - --accept-zid
      - "${FORESIGHT_EDGE_ID_2:?the second edge machine's router id}"
    networks: [swarm, hosts]
    ports:
      - "7447:7447"                 # the edge machines' routers connect here

networks:
  hosts: {}                         # a plain bridge: reachable through the published port
