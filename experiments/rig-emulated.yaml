# Rig file for the emulated rig: `port: emulated` makes softbot start the pressure-board and
# Aurora emulators in-process, on pseudo-terminals, and talk to them over real serial I/O
# (pyserial), exactly as to the lab devices. Works out of the box:
#   softbot hw check --rig rig-emulated
#   softbot run exp1 --plant hardware --rig rig-emulated
# To run the emulators in their own process instead (e.g. to watch them with a second client):
#   softbot hw emulate --rig rig-emulated --write-rig /tmp/rig-live.yaml
# and use /tmp/rig-live.yaml (it names the pty paths) while that process runs.
name: emulated rig (pressure board + NDI Aurora emulators)

board:
  port: emulated
  n_channels: 6
  max_kpa: 250.0              # the QP's p_max (docs/design.md §11)
  rate_limit_kpa_per_s: 1000.0
  watchdog_ms: 500
  timeout_s: 0.2
  retries: 2

tracker:
  port: emulated
  baud: 115200
  timeout_s: 0.5
  retries: 2
  tip: {port: 1}
  middle: {port: 2}           # used by two-module runs only

# tracker -> experiment frame (mm). A shifted, rotated field generator, so the transform is
# exercised: the Aurora reports positions in its own frame, softbot converts them.
registration:
  - [0.0, -1.0, 0.0, 10.0]
  - [1.0, 0.0, 0.0, -20.0]
  - [0.0, 0.0, 1.0, 150.0]
  - [0.0, 0.0, 0.0, 1.0]

safety:
  max_bad_replies: 3
  tracker_missing_timeout_s: 0.5
  ramp_s: 1.0
  fault_on_watchdog: true
  max_position_age_s: 0.5     # positions older than this (s since the TX request) are a fault, e.g. with tracker.slow
                              # (the lab rig's 0.25 s, doubled: the emulators share the host's CPU)
  max_late_replies: 5         # more than 5 of a device's last 50 requests answered late or not at all: a fault

emulator:
  physics: auto               # softbot_cli.plants.emulator_physics if present, else the linear stand-in
  tau_s: 0.15                 # regulator lag, as on the virtual rig (docs/design.md §13)
  sample_hz: 40.0             # Aurora update rate
  noise_mm: 0.0
  seed: 0
  speed: 1.0                  # robot seconds per wall second; e.g. 10 runs emulated experiments 10x faster
  faults: []                  # e.g. ["board.disconnect:5.0"], see docs/hardware.md
