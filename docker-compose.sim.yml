# GENERATED from apad-sim.toml by `swarmdock wiring --compose`; edit the wiring file, not this.
# One aPad: a Zenoh router (the vehicle's own) and every service as its own container, each a
# client of the router. The router listens on the vehicle's WiFi and dials the shore's and the
# other aPads' routers (Zenoh >= 1.9: peers do not relay; vehicles mesh through their routers).
#
#   VEHICLE=apad1 SWARM_ROUTERS='["tcp/shore.local:7447","tcp/apad2.local:7447"]' docker compose -f docker-compose.sim.yml up
#
# Not exercised here: the development machine has no Docker engine. `swarmdock up` runs the
# same set of processes without Docker.
x-service: &service
  image: swarmdock-vehicle:latest
  build: {context: ., target: vehicle}
  restart: unless-stopped
  network_mode: host
  ipc: host  # one /dev/shm: the camera's raw frames reach the detectors in shared memory
  environment:
    SWARMDOCK_VEHICLE_ID: ${VEHICLE:-apad1}
    SWARMDOCK_NAMESPACE: ${NAMESPACE:-swarmdock}
    SWARMDOCK_ZENOH__MODE: client
    SWARMDOCK_ZENOH__CONNECT: '["tcp/127.0.0.1:7447"]'
    SWARMDOCK_CLOCK: sim
  depends_on: [router]

services:
  router:
    image: eclipse/zenoh:1.10.2
    restart: unless-stopped
    network_mode: host
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting", "--cfg", 'connect/endpoints:${SWARM_ROUTERS:-[]}']

  sim:
    <<: *service
    command: ["sim", "--clock", "wall"]
    healthcheck:
      test: ["CMD", "swarmdock", "health", "sim"]
      interval: 10s
      timeout: 5s
      retries: 3

  camera:
    <<: *service
    command: ["camera", "--set", "driver=sim", "--set", "pan_driver=sim"]
    healthcheck:
      test: ["CMD", "swarmdock", "health", "camera"]
      interval: 10s
      timeout: 5s
      retries: 3

  motion:
    <<: *service
    command: ["motion", "--set", "driver=sim"]
    healthcheck:
      test: ["CMD", "swarmdock", "health", "motion"]
      interval: 10s
      timeout: 5s
      retries: 3

  charger:
    <<: *service
    command: ["charger", "--set", "driver=sim"]
    healthcheck:
      test: ["CMD", "swarmdock", "health", "charger"]
      interval: 10s
      timeout: 5s
      retries: 3

  hue:
    <<: *service
    command: ["hue"]
    healthcheck:
      test: ["CMD", "swarmdock", "health", "hue"]
      interval: 10s
      timeout: 5s
      retries: 3

  nn:
    <<: *service
    command: ["nn", "--set", "threads=1", "--set", "nice=10"]
    healthcheck:
      test: ["CMD", "swarmdock", "health", "nn"]
      interval: 10s
      timeout: 5s
      retries: 3

  fusion:
    <<: *service
    command: ["fusion"]
    healthcheck:
      test: ["CMD", "swarmdock", "health", "fusion"]
      interval: 10s
      timeout: 5s
      retries: 3

  align:
    <<: *service
    command: ["align", "--set", "nice=10"]
    healthcheck:
      test: ["CMD", "swarmdock", "health", "align"]
      interval: 10s
      timeout: 5s
      retries: 3

  docking:
    <<: *service
    command: ["docking"]
    healthcheck:
      test: ["CMD", "swarmdock", "health", "docking"]
      interval: 10s
      timeout: 5s
      retries: 3

  broker:
    <<: *service
    command: ["broker"]
    healthcheck:
      test: ["CMD", "swarmdock", "health", "broker"]
      interval: 10s
      timeout: 5s
      retries: 3
