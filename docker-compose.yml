# GENERATED from apad-real.toml by `swarmdock wiring --compose`; edit the wiring file, not this.
# One aPad: a Zenoh router (the vehicle's own) and every service as its own container, each a
# client of the router. The router listens on the vehicle's WiFi so routers on other aPads and on
# shore connect to it (Zenoh >= 1.9: peers do not relay; vehicles mesh through their routers).
#
#   VEHICLE=apad1 docker compose up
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
    SWARMDOCK_CLOCK: wall
  depends_on: [router]

services:
  router:
    image: eclipse/zenoh:1.10.2
    restart: unless-stopped
    network_mode: host
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]

  camera:
    <<: *service
    command: ["camera", "--set", "driver=video", "--set", "source=/dev/video0", "--set", "pan_driver=serial", "--set", "pan_port=/dev/ttyUSB1"]
    devices: ["/dev/video0:/dev/video0", "/dev/ttyUSB1:/dev/ttyUSB1"]

  motion:
    <<: *service
    command: ["motion", "--set", "driver=serial", "--set", "port=/dev/ttyUSB0"]
    devices: ["/dev/ttyUSB0:/dev/ttyUSB0"]

  charger:
    <<: *service
    command: ["charger", "--set", "driver=serial", "--set", "port=/dev/ttyUSB2"]
    devices: ["/dev/ttyUSB2:/dev/ttyUSB2"]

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
