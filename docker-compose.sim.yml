# GENERATED from apad-sim.toml by `swarmdock wiring --compose`; edit the wiring file, not this.
# One aPad: a Zenoh router (the vehicle's own) and every service as its own container, each a
# client of the router. The router listens on the vehicle's WiFi so routers on other aPads and on
# shore connect to it (Zenoh >= 1.9: peers do not relay; vehicles mesh through their routers).
#
#   VEHICLE=apad1 docker compose -f docker-compose.sim.yml up
#
# Not exercised here: the development machine has no Docker engine. `swarmdock up` runs the
# same set of processes without Docker.
x-service: &service
  image: swarmdock:latest
  build: .
  restart: unless-stopped
  network_mode: host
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
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]

  sim:
    <<: *service
    command: ["sim", "--clock", "wall"]

  camera:
    <<: *service
    command: ["camera", "--set", "driver=sim", "--set", "pan_driver=sim"]

  motion:
    <<: *service
    command: ["motion", "--set", "driver=sim"]

  charger:
    <<: *service
    command: ["charger", "--set", "driver=sim"]

  hue:
    <<: *service
    command: ["hue"]

  nn:
    <<: *service
    command: ["nn", "--set", "threads=1"]

  fusion:
    <<: *service
    command: ["fusion"]

  align:
    <<: *service
    command: ["align"]

  docking:
    <<: *service
    command: ["docking"]
