# Lean images per role, from one file (the compose files pick the stage):
#   vehicle: every aPad service (camera, detectors, fusion, docking, boards, broker, sim) and the
#            `swarmdock` command; no dashboard, evaluation, benchmark or training libraries
#   shore:   the vehicle image plus the dashboards portion (rerun) for the operator dashboard
# Third-party versions are pinned by requirements.lock (scripts/lock). Runs as a non-root user.
# (Not exercised here: the development machine has no Docker engine.)
FROM python:3.11-slim AS base
# libglib for OpenCV's headless wheel; nothing else from Debian
RUN apt-get update && apt-get install -y --no-install-recommends libglib2.0-0 \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --create-home --groups dialout,video swarmdock
WORKDIR /opt/swarmdock
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 RERUN_ANALYTICS=0
COPY requirements.lock ./

FROM base AS vehicle
COPY schemas ./schemas
COPY runtime ./runtime
COPY sim ./sim
COPY edge ./edge
COPY services ./services
COPY swarm ./swarm
COPY tools ./tools
RUN pip install -c requirements.lock ./schemas ./runtime ./sim ./edge ./services ./swarm ./tools
USER swarmdock
ENTRYPOINT ["swarmdock"]

FROM vehicle AS shore
USER root
COPY dashboards ./dashboards
RUN pip install -c requirements.lock ./dashboards
USER swarmdock
