fps: 30.0
object:
  type: stick
  length_mm: 1200.0
  radius_mm: 15.0
subject:
  scale: 1.03
