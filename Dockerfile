# One image for every swarmdock service; the compose files pick the service per container.
# (Not exercised here: the development machine has no Docker engine.)
FROM python:3.11-slim
RUN apt-get update && apt-get install -y --no-install-recommends libgl1 libglib2.0-0 \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /opt/swarmdock
COPY . .
# every portion of the swarmdock namespace (one distribution per top-level folder), then the meta
RUN pip install --no-cache-dir ./schemas ./runtime ./sim ./edge ./services ./swarm ./dashboards \
    ./tools . && useradd --system --create-home swarmdock
USER swarmdock
ENV RERUN_ANALYTICS=0
ENTRYPOINT ["swarmdock"]
