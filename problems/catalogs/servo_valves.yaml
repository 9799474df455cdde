# ILLUSTRATIVE VALUES — replace with your supplier's data sheet before building anything.
# Flow-control servo valves rated, as is usual, at 7 MPa total pressure drop (3.5 MPa per
# land); the model's no-load flow at supply P_s is rated_flow x sqrt(P_s / 7 MPa).
name: Flow-control servo valves (illustrative)
valves:
  - {part: SV-small-3.8,  rated_flow: 3.8 L/min,  rated_pressure_drop: 7 MPa, bandwidth: 160 Hz, rated_current: 15 mA}
  - {part: SV-small-5.7,  rated_flow: 5.7 L/min,  rated_pressure_drop: 7 MPa, bandwidth: 107 Hz, rated_current: 15 mA}
  - {part: SV-medium-9.5, rated_flow: 9.5 L/min,  rated_pressure_drop: 7 MPa, bandwidth: 90 Hz,  rated_current: 40 mA}
