# One image for every swarmdock service; the compose file picks the service per container.
# (Not exercised here: the development machine has no Docker engine.)
FROM python:3.11-slim
RUN apt-get update && apt-get install -y --no-install-recommends libgl1 libglib2.0-0 \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /opt/swarmdock
COPY . .
RUN pip install --no-cache-dir .
ENV RERUN_ANALYTICS=0
ENTRYPOINT ["swarmdock"]
