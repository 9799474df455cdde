# A slow, heavy, low-impedance actuator for a lower-limb rehabilitation exoskeleton: it must
# carry a patient's leg and be nearly transparent when the patient moves it. Numbers are
# engineering estimates from the task, not one device's data sheet.
name: Rehabilitation exoskeleton knee actuator
requirements:
  force: 1200 N                            # 60 Nm sit-to-stand assistance at a 50 mm lever
  speed: 0.1 m/s                           # 2 rad/s knee motion at 50 mm: slow, therapist-paced
  power: {force: 800 N, speed: 0.08 m/s}   # 64 W during the assisted stand
  large_force_bandwidth: 3 Hz              # gait-rate force profiles (about 1 Hz strides and harmonics)
  force_bandwidth: 8 Hz
  impedance: {max: 1.5 kN/m, up_to: 1.5 Hz} # transparency: under 15 N against 10 mm of patient motion at stride rates
  force_resolution: 0.3 N                  # fine assistance levels near zero force
  spring_travel: 30 mm                     # a long, soft spring (series-elastic, compliant to the wearer)
design:
  supply_pressure: 6 MPa                   # a low pressure chosen for work next to a person
  valve_rated_flow: 2 L/min                # a small servo valve, fixed by the choice of part
  valve_bandwidth: 80 Hz
  sensor_resolution: 1 um
  spring_rate: {min: 5 kN/m, max: 500 kN/m}
  piston_area: {min: 0.5 cm^2, max: 6 cm^2}
  kappa: {min: 0.1, max: 100}
  I: {min: 0.01, max: 10}
objective:
  weights: {impedance: 2, large_force_bandwidth: 1, power: 1}   # transparency first: twice the log-margin
pareto: {objectives: [large_force_bandwidth, impedance], points: 30}
baseline: {spring_rate: 60 kN/m, piston_area: 2.5 cm^2, kappa: 2, I: 0.3}
