# Experiment 2's protocol on paths beyond centred circles and squares (softbot_cli/experiment/
# trajectory.py lists every kind and key). Units: mm, s, degrees. One lap each (--laps overrides;
# a path that does not close, like the recorded one, runs once whatever laps says).
experiment: exp2

protocol:
  modules: 1
  dt: 0.1
  home: [0, 0, 50]
  lead_in_steps: 20
  laps: 1
  trajectories:
    - {name: F30, shape: figure8, size: 30, z: 55, steps_per_lap: 100}           # lemniscate of Gerono, 30 mm wide
    - {name: C20-off, shape: circle, size: 20, z: 55, centre: [8, -5], steps_per_lap: 100}
    - {name: H30, shape: helix, size: 30, z: 50.5, rise: 5, steps_per_lap: 100}  # rises 5 mm per lap (2 laps leave the reach)
    - {name: H30-r4, shape: helix, size: 30, z: 51, rise: 4, steps_per_lap: 100} # 2 laps within the reach at 15 mm
    - {name: L3-2, shape: lissajous, a: 12, b: 10, ratio: [3, 2], z: 55, steps_per_lap: 200}
    - {name: S2-12, shape: spiral, r_start: 2, r_end: 12, turns: 2, z: 55, steps_per_lap: 100}
    - {name: C30-tilt, shape: circle, size: 30, z: 55, tilt_deg: 10, start_deg: 90, steps_per_lap: 100}
    - {name: recorded, shape: waypoints, file: recorded-path.csv}               # 60 s, its own times
