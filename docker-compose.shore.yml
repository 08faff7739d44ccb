# GENERATED from shore-real.toml by `swarmdock wiring --compose`; edit the wiring file, not this.
# The shore station: a Zenoh router the aPads' routers dial over the WiFi, the voting broker
# (the swarm's request table; its ledger and the aMussels' data logs, the swarm's store, in
# ./store) and the operator dashboard (rerun's web viewer on http://<shore>:9090).
#
#   docker compose -f docker-compose.shore.yml up
#
# Not exercised here: the development machine has no Docker engine. `swarmdock up` runs the
# same set of processes without Docker.
x-service: &service
  image: swarmdock-shore:latest
  build: {context: ., target: shore}
  restart: unless-stopped
  network_mode: host
  ipc: host  # one /dev/shm: the camera's raw frames reach the detectors in shared memory
  environment:
    SWARMDOCK_VEHICLE_ID: ${VEHICLE:-shore}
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

  broker:
    <<: *service
    command: ["broker", "--set", "voter_only=true", "--set", "ledger=/var/lib/swarmdock/broker-shore.sqlite", "--set", "zenoh.tls.certificate=/etc/swarmdock/certs/${VEHICLE:-shore}-broker.pem", "--set", "zenoh.tls.private_key=/etc/swarmdock/certs/${VEHICLE:-shore}-broker.key"]
    volumes: ["./certs:/etc/swarmdock/certs:ro", "./store:/var/lib/swarmdock"]
    healthcheck:
      test: ["CMD", "swarmdock", "health", "broker", "--set", "zenoh.tls.certificate=/etc/swarmdock/certs/${VEHICLE:-shore}-broker.pem", "--set", "zenoh.tls.private_key=/etc/swarmdock/certs/${VEHICLE:-shore}-broker.key"]
      interval: 10s
      timeout: 5s
      retries: 3

  dashboard:
    <<: *service
    command: ["dashboard", "--set", "serve=true", "--set", "follow=apad1", "--set", "zenoh.tls.certificate=/etc/swarmdock/certs/${VEHICLE:-shore}-dashboard.pem", "--set", "zenoh.tls.private_key=/etc/swarmdock/certs/${VEHICLE:-shore}-dashboard.key"]
    volumes: ["./certs:/etc/swarmdock/certs:ro"]
    healthcheck:
      test: ["CMD", "swarmdock", "health", "dashboard", "--set", "zenoh.tls.certificate=/etc/swarmdock/certs/${VEHICLE:-shore}-dashboard.pem", "--set", "zenoh.tls.private_key=/etc/swarmdock/certs/${VEHICLE:-shore}-dashboard.key"]
      interval: 10s
      timeout: 5s
      retries: 3
