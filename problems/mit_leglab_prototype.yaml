name: MIT Leg Lab hydro-elastic prototype
requirements:
  force: 2000 N
  speed: 0.5 m/s
  power: {force: 2000 N, speed: 0.5 m/s}
  large_force_bandwidth: 20 Hz
  force_bandwidth: 30 Hz
  impedance: {max: 30 kN/m, up_to: 3 Hz}
  force_resolution: 1 N
design:
  supply_pressure: 20 MPa
  valve_rated_flow: 9.7 L/min
  valve_bandwidth: 107 Hz
  sensor_resolution: 1.6 um
  spring_rate: {min: 20 kN/m, max: 2 MN/m}
  piston_area: {min: 0.5 cm^2, max: 5 cm^2}
  kappa: {min: 0.1, max: 100}
  I: {min: 0.01, max: 10}
baseline: {spring_rate: 315 kN/m, piston_area: 1.29 cm^2, kappa: 2, I: 0.3}
