# GENERATED from apad-real.toml by `swarmdock wiring --compose`; edit the wiring file, not this.
# One aPad: a Zenoh router (the vehicle's own) and every service as its own container, each a
# client of the router. The router listens on the vehicle's WiFi and dials the shore's and the
# other aPads' routers (Zenoh >= 1.9: peers do not relay; vehicles mesh through their routers).
#
#   VEHICLE=apad1 SWARM_ROUTERS='["tcp/shore.local:7447","tcp/apad2.local:7447"]' docker compose up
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
    SWARMDOCK_ZENOH__CONNECT: '["tls/127.0.0.1:7447"]'
    SWARMDOCK_CLOCK: wall
    SWARMDOCK_ZENOH__TLS__ROOT_CA: /etc/swarmdock/certs/ca.pem
  depends_on: [router]

services:
  router:
    image: eclipse/zenoh:1.10.2
    restart: unless-stopped
    network_mode: host
    command: ["-c", "/etc/swarmdock/router.json5"]
    volumes: ["./certs:/etc/swarmdock/certs:ro", "./router.json5:/etc/swarmdock/router.json5:ro"]

  camera:
    <<: *service
    command: ["camera", "--set", "driver=video", "--set", "source=/dev/video0", "--set", "pan_driver=serial", "--set", "pan_port=/dev/ttyUSB1", "--set", "zenoh.tls.certificate=/etc/swarmdock/certs/${VEHICLE:-apad1}-camera.pem", "--set", "zenoh.tls.private_key=/etc/swarmdock/certs/${VEHICLE:-apad1}-camera.key"]
    devices: ["/dev/video0:/dev/video0", "/dev/ttyUSB1:/dev/ttyUSB1"]
    volumes: ["./certs:/etc/swarmdock/certs:ro"]
    healthcheck:
      test: ["CMD", "swarmdock", "health", "camera", "--set", "zenoh.tls.certificate=/etc/swarmdock/certs/${VEHICLE:-apad1}-camera.pem", "--set", "zenoh.tls.private_key=/etc/swarmdock/certs/${VEHICLE:-apad1}-camera.key"]
      interval: 10s
      timeout: 5s
      retries: 3

  motion:
    <<: *service
    command: ["motion", "--set", "driver=serial", "--set", "port=/dev/ttyUSB0", "--set", "zenoh.tls.certificate=/etc/swarmdock/certs/${VEHICLE:-apad1}-motion.pem", "--set", "zenoh.tls.private_key=/etc/swarmdock/certs/${VEHICLE:-apad1}-motion.key"]
    devices: ["/dev/ttyUSB0:/dev/ttyUSB0"]
    volumes: ["./certs:/etc/swarmdock/certs:ro"]
    healthcheck:
      test: ["CMD", "swarmdock", "health", "motion", "--set", "zenoh.tls.certificate=/etc/swarmdock/certs/${VEHICLE:-apad1}-motion.pem", "--set", "zenoh.tls.private_key=/etc/swarmdock/certs/${VEHICLE:-apad1}-motion.key"]
      interval: 10s
      timeout: 5s
      retries: 3

  charger:
    <<: *service
    command: ["charger", "--set", "driver=serial", "--set", "port=/dev/ttyUSB2", "--set", "zenoh.tls.certificate=/etc/swarmdock/certs/${VEHICLE:-apad1}-charger.pem", "--set", "zenoh.tls.private_key=/etc/swarmdock/certs/${VEHICLE:-apad1}-charger.key"]
    devices: ["/dev/ttyUSB2:/dev/ttyUSB2"]
    volumes: ["./certs:/etc/swarmdock/certs:ro"]
    healthcheck:
      test: ["CMD", "swarmdock", "health", "charger", "--set", "zenoh.tls.certificate=/etc/swarmdock/certs/${VEHICLE:-apad1}-charger.pem", "--set", "zenoh.tls.private_key=/etc/swarmdock/certs/${VEHICLE:-apad1}-charger.key"]
      interval: 10s
      timeout: 5s
      retries: 3

  hue:
    <<: *service
    command: ["hue", "--set", "zenoh.tls.certificate=/etc/swarmdock/certs/${VEHICLE:-apad1}-hue.pem", "--set", "zenoh.tls.private_key=/etc/swarmdock/certs/${VEHICLE:-apad1}-hue.key"]
    volumes: ["./certs:/etc/swarmdock/certs:ro"]
    healthcheck:
      test: ["CMD", "swarmdock", "health", "hue", "--set", "zenoh.tls.certificate=/etc/swarmdock/certs/${VEHICLE:-apad1}-hue.pem", "--set", "zenoh.tls.private_key=/etc/swarmdock/certs/${VEHICLE:-apad1}-hue.key"]
      interval: 10s
      timeout: 5s
      retries: 3

  nn:
    <<: *service
    command: ["nn", "--set", "threads=1", "--set", "nice=10", "--set", "zenoh.tls.certificate=/etc/swarmdock/certs/${VEHICLE:-apad1}-nn.pem", "--set", "zenoh.tls.private_key=/etc/swarmdock/certs/${VEHICLE:-apad1}-nn.key"]
    volumes: ["./certs:/etc/swarmdock/certs:ro"]
    healthcheck:
      test: ["CMD", "swarmdock", "health", "nn", "--set", "zenoh.tls.certificate=/etc/swarmdock/certs/${VEHICLE:-apad1}-nn.pem", "--set", "zenoh.tls.private_key=/etc/swarmdock/certs/${VEHICLE:-apad1}-nn.key"]
      interval: 10s
      timeout: 5s
      retries: 3

  fusion:
    <<: *service
    command: ["fusion", "--set", "zenoh.tls.certificate=/etc/swarmdock/certs/${VEHICLE:-apad1}-fusion.pem", "--set", "zenoh.tls.private_key=/etc/swarmdock/certs/${VEHICLE:-apad1}-fusion.key"]
    volumes: ["./certs:/etc/swarmdock/certs:ro"]
    healthcheck:
      test: ["CMD", "swarmdock", "health", "fusion", "--set", "zenoh.tls.certificate=/etc/swarmdock/certs/${VEHICLE:-apad1}-fusion.pem", "--set", "zenoh.tls.private_key=/etc/swarmdock/certs/${VEHICLE:-apad1}-fusion.key"]
      interval: 10s
      timeout: 5s
      retries: 3

  align:
    <<: *service
    command: ["align", "--set", "nice=10", "--set", "zenoh.tls.certificate=/etc/swarmdock/certs/${VEHICLE:-apad1}-align.pem", "--set", "zenoh.tls.private_key=/etc/swarmdock/certs/${VEHICLE:-apad1}-align.key"]
    volumes: ["./certs:/etc/swarmdock/certs:ro"]
    healthcheck:
      test: ["CMD", "swarmdock", "health", "align", "--set", "zenoh.tls.certificate=/etc/swarmdock/certs/${VEHICLE:-apad1}-align.pem", "--set", "zenoh.tls.private_key=/etc/swarmdock/certs/${VEHICLE:-apad1}-align.key"]
      interval: 10s
      timeout: 5s
      retries: 3

  docking:
    <<: *service
    command: ["docking", "--set", "zenoh.tls.certificate=/etc/swarmdock/certs/${VEHICLE:-apad1}-docking.pem", "--set", "zenoh.tls.private_key=/etc/swarmdock/certs/${VEHICLE:-apad1}-docking.key"]
    volumes: ["./certs:/etc/swarmdock/certs:ro"]
    healthcheck:
      test: ["CMD", "swarmdock", "health", "docking", "--set", "zenoh.tls.certificate=/etc/swarmdock/certs/${VEHICLE:-apad1}-docking.pem", "--set", "zenoh.tls.private_key=/etc/swarmdock/certs/${VEHICLE:-apad1}-docking.key"]
      interval: 10s
      timeout: 5s
      retries: 3

  broker:
    <<: *service
    command: ["broker", "--set", "zenoh.tls.certificate=/etc/swarmdock/certs/${VEHICLE:-apad1}-broker.pem", "--set", "zenoh.tls.private_key=/etc/swarmdock/certs/${VEHICLE:-apad1}-broker.key"]
    volumes: ["./certs:/etc/swarmdock/certs:ro"]
    healthcheck:
      test: ["CMD", "swarmdock", "health", "broker", "--set", "zenoh.tls.certificate=/etc/swarmdock/certs/${VEHICLE:-apad1}-broker.pem", "--set", "zenoh.tls.private_key=/etc/swarmdock/certs/${VEHICLE:-apad1}-broker.key"]
      interval: 10s
      timeout: 5s
      retries: 3
