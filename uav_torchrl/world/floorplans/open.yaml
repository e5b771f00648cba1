# An empty hall: only the outer boundary. Coordinates in metres for a hall of side area_m.
name: open
area_m: 500
walls: []
