# The default hall (paper: "the UAVs can only fly along several particular routes without
# running into the walls"). Four rooms around a cross of walls, with doorways 2 zones (31.25 m)
# wide, and two partial walls that make the corner rooms L-shaped, so the UAVs that start above
# the base stations at (0, 0) and (500, 500) must fly through doorways to reach the far rooms.
# Walls run along zone borders (multiples of 15.625 m = 500 / 32). Each wall is [x0, y0, x1, y1]
# in metres; they are rescaled when the environment's area_m differs from area_m here.
name: paper_hall
area_m: 500
walls:
  # vertical wall x = 250 with doorways y in [109.375, 140.625] and [359.375, 390.625]
  - [250, 0, 250, 109.375]
  - [250, 140.625, 250, 359.375]
  - [250, 390.625, 250, 500]
  # horizontal wall y = 250 with doorways x in [109.375, 140.625] and [359.375, 390.625]
  - [0, 250, 109.375, 250]
  - [140.625, 250, 359.375, 250]
  - [390.625, 250, 500, 250]
  # partial walls inside the two base-station rooms
  - [125, 62.5, 125, 187.5]
  - [375, 312.5, 375, 437.5]
  # partial walls inside the two far rooms
  - [62.5, 375, 187.5, 375]
  - [312.5, 125, 437.5, 125]
