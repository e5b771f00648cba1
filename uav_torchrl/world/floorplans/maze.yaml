# A serpentine maze of eight corridors 62.5 m (4 zones) wide: a single route joins the two
# base-station corners. Walls run along zone borders; [x0, y0, x1, y1] in metres.
name: maze
area_m: 500
walls:
  - [62.5, 0, 62.5, 375]
  - [125, 62.5, 125, 500]
  - [187.5, 0, 187.5, 437.5]
  - [250, 62.5, 250, 500]
  - [312.5, 0, 312.5, 437.5]
  - [375, 62.5, 375, 500]
  - [437.5, 0, 437.5, 437.5]
  # half-width stubs that narrow three corridors
  - [125, 250, 156.25, 250]
  - [281.25, 250, 312.5, 250]
  - [375, 187.5, 406.25, 187.5]
