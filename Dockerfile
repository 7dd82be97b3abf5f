# One image for every node of a Foresight fleet (router, world, orchestrator, agent): the
# package installed with pip, run as a non-root user. compose.yaml picks the node through
# the command: the entrypoint is `python -m`, so `command: ["agent", "--run", ...]` runs
# `python -m agent --run ...` (tests/integration/test_compose_topology.py runs the same lines).
#
#   docker build -t foresight:local --build-arg FORESIGHT_REVISION=$(git rev-parse HEAD) .
#
# Nothing is downloaded at run time: the nodes only talk Zenoh over the compose network.
FROM python:3.11-slim

# No .git in the image: the revision comes in as a build argument and goes into every
# run's provenance.json (as image_revision).
ARG FORESIGHT_REVISION=unknown

ENV PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    NUMBA_CACHE_DIR=/home/foresight/.cache/numba \
    MPLCONFIGDIR=/home/foresight/.cache/matplotlib \
    FORESIGHT_REVISION=${FORESIGHT_REVISION}

RUN useradd --create-home --uid 10001 --user-group --shell /usr/sbin/nologin foresight \
 && mkdir -p /runs \
 && chown foresight:foresight /runs

# .dockerignore lets in only pyproject.toml, README.md and the four packages. A plain
# install (package discovery picks up foresight.bus); the import check fails the build if any
# node module is missing from site-packages.
COPY . /opt/foresight
RUN pip install /opt/foresight \
 && cd / && python -c "import foresight.bus, agent.node, world.node, orchestrator.cli, orchestrator.fleet.attach, orchestrator.fleet.launch"

USER foresight
WORKDIR /home/foresight

# Compile the numba kernels once, into the image (NUMBA_CACHE_DIR): otherwise every agent
# container would compile them again at start-up. Batch shapes (the world's judge) and one
# robot's shapes (an agent), for each controller.
RUN python -c "from foresight.core.params import Config; from agent.robot import warm_up; from orchestrator.sim.batch import simulate; [(warm_up(c), simulate(c)) for c in (Config().replace(run__method=m, run__runs=1, run__robots=3, obstacles__count=1, run__steps=5) for m in ('naive', 'pred', 'voro'))]"

# A named volume mounted here starts with this ownership, so the non-root nodes can write.
VOLUME ["/runs"]

ENTRYPOINT ["python", "-m"]
CMD ["orchestrator", "--help"]
