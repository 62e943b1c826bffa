# Rig file template for the real lab rig (paper §IV-A): copy, edit the ports and the registration,
# then `softbot hw check --rig my-rig.yaml` before any run. Wiring and protocol: docs/hardware.md.
# Units: kPa, mm, s (ms where the key says so).
name: soft robot lab rig (Arduino Due + Camozzi K8P regulators, NDI Aurora)

board:                          # pressure board: Arduino Due running firmware/softbot_pb
  port: /dev/ttyACM0            # the Due's *native* USB port (udev: /dev/serial/by-id/usb-Arduino_LLC_Arduino_Due-if00)
  baud: 115200                  # ignored by USB CDC; never 1200 (that erases the Due's flash)
  timeout_s: 0.2                # per reply
  retries: 2                    # re-sends of one command after a bad reply (same seq: idempotent)
  n_channels: 6                 # regulators wired: 3 per module (ch 0,1 = DAC0/DAC1, ch 2-5 = MCP4728 A-D)
  max_kpa: 250.0                # never commanded above this; <= 400 (regulator full scale at 10 V)
  rate_limit_kpa_per_s: 1000.0  # max change of any set-point per second (100 kPa per 0.1 s step)
  watchdog_ms: 500              # firmware vents all channels when no valid command arrives this long

tracker:                        # NDI Aurora System Control Unit, serial (USB-serial adapter)
  port: /dev/ttyUSB0            # udev: /dev/serial/by-id/usb-NDI_...; starts at 9600 baud after a reset
  baud: 115200                  # switched to with COMM after INIT (9600 ... 921600)
  timeout_s: 0.5
  retries: 2
  tip: {port: 1}                # SCU port of the tip sensor (add channel: 1 for the 2nd sensor of a 5-DOF splitter)
  middle: {port: 2}             # two-module robots: sensor at the module junction (omit for one module)
  # or fix the port handles instead: tip: {handle: "0A"}

# Board channel (0-based) of each actuator of the robot, by its name in the robot description file
# (docs/robots.md; the paper's robot: pair-0 ... pair-5). Leave it out for the wiring above
# (actuator k on channel k). E.g. three-chamber on regulators 2, 0, 1:
# channels: {chamber-0: 2, chamber-1: 0, chamber-2: 1}

# Tracker frame -> experiment frame (docs/design.md §3: origin on the robot axis at the top face of
# the base clamp, +z along the robot). p_exp = R p_tracker + t. Fit it with a tracked pointer:
#   softbot hw register --rig my-rig.yaml --points points.yaml --write
registration:
  - [1.0, 0.0, 0.0, 0.0]
  - [0.0, 1.0, 0.0, 0.0]
  - [0.0, 0.0, 1.0, 0.0]
  - [0.0, 0.0, 0.0, 1.0]

safety:
  max_bad_replies: 3            # consecutive bad replies (timeout, bad CRC, garbled) from either device -> fault
  tracker_missing_timeout_s: 0.5  # a tool may be MISSING / out of volume this long (plant time), then fault
  ramp_s: 2.0                   # after start the pressure ceiling rises from 0 to max_kpa over this
  fault_on_watchdog: true       # a firmware watchdog trip during a run stops the run (false: an event)
  max_step_gap_s: 10.0          # keep-alive bridges controller steps up to this long; 0 = off
  max_position_age_s: 0.25      # a tracker position older than this (s since its TX request) when handed to the controller -> fault
  max_late_replies: 5           # more than this many requests of the last 50 to one device without a reply in time -> fault

# Every fault, Ctrl-C or normal end vents all channels (X) before softbot exits; if the board cannot
# be reached, its watchdog vents within watchdog_ms. Add a mechanical relief valve per chamber line
# set a little above max_kpa: it is the only protection against an electronic failure.
