# One aPad: a Zenoh router (the vehicle's own) and every service as its own container, each a
# client of the router. The router listens on the vehicle's WiFi so routers on other aPads and on
# shore connect to it (Zenoh >= 1.9: peers do not relay; vehicles mesh through their routers).
#
#   VEHICLE=apad1 docker compose up            # simulated vehicle (the default profile)
#   VEHICLE=apad1 docker compose --profile real up   # real hardware: no simulator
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
    SWARMDOCK_CLOCK: ${CLOCK:-sim}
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
    profiles: ["", "sim"]
  camera:
    <<: *service
    command: ["camera"]
    # real camera: SWARMDOCK_DRIVER=video SWARMDOCK_SOURCE=0 and map /dev/video0 in

  hue:
    <<: *service
    command: ["hue"]
  nn:
    <<: *service
    command: ["nn", "--set", "threads=1"]
  fusion:
    <<: *service
    command: ["fusion"]
  docking:
    <<: *service
    command: ["docking"]
  motion:
    <<: *service
    command: ["motion"]
  charger:
    <<: *service
    command: ["charger"]
  dashboard:
    <<: *service
    command: ["dashboard", "--out", "/data/swarmdock.rrd"]
    volumes: ["./data:/data"]
