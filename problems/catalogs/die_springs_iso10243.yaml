# ILLUSTRATIVE VALUES — replace with your supplier's data sheet before building anything.
# Die compression springs colour-coded by ISO 10243 (green light, blue medium, red heavy,
# yellow extra heavy duty). JIS B5012 uses the same colours for different duties: do not
# mix the two series by colour. Rates and usable travels below are of the right order for
# 25 mm and 32 mm hole diameters and 64 mm free length, not any maker's figures.
name: ISO 10243 die springs, 64 mm free length (illustrative)
standard: ISO 10243
springs:
  - {part: ISO10243-25x64-green,  rate: 35 N/mm,  max_travel: 19 mm, outer_diameter: 24.5 mm, free_length: 64 mm, mass: 0.09 kg}
  - {part: ISO10243-25x64-blue,   rate: 70 N/mm,  max_travel: 16 mm, outer_diameter: 24.5 mm, free_length: 64 mm, mass: 0.11 kg}
  - {part: ISO10243-25x64-red,    rate: 140 N/mm, max_travel: 13 mm, outer_diameter: 24.5 mm, free_length: 64 mm, mass: 0.13 kg}
  - {part: ISO10243-25x64-yellow, rate: 250 N/mm, max_travel: 10 mm, outer_diameter: 24.5 mm, free_length: 64 mm, mass: 0.15 kg}
  - {part: ISO10243-32x64-green,  rate: 60 N/mm,  max_travel: 22 mm, outer_diameter: 31.5 mm, free_length: 64 mm, mass: 0.16 kg}
  - {part: ISO10243-32x64-blue,   rate: 110 N/mm, max_travel: 19 mm, outer_diameter: 31.5 mm, free_length: 64 mm, mass: 0.19 kg}
  - {part: ISO10243-32x64-red,    rate: 220 N/mm, max_travel: 16 mm, outer_diameter: 31.5 mm, free_length: 64 mm, mass: 0.23 kg}
  - {part: ISO10243-32x64-yellow, rate: 380 N/mm, max_travel: 12 mm, outer_diameter: 31.5 mm, free_length: 64 mm, mass: 0.27 kg}
