"""hoitrack: track a person interacting with a held stick in calibrated multi-camera captures.

Implements Kjellstrom, Kragic & Black, *Tracking People Interacting with Objects* (CVPR 2010).

Conventions used throughout the package
---------------------------------------
- World units are millimetres; the world frame is right-handed, Z up, ground plane z = 0.
- Cameras follow OpenCV: ``x_cam = R @ x_world + t``, distortion ``(k1, k2, p1, p2, k3)``,
  pixel (0, 0) is the centre of the top-left pixel, images are indexed ``[row, col]``.
- Angles are radians in code and in HDF5 files; YAML meant for people says ``_deg`` explicitly.
- Geometry and cameras are float64; masks are bool (uint8 on disk).
- Every random function takes ``rng: numpy.random.Generator``.

Shape letters used in docstrings
--------------------------------
P particles, C cameras/views, J joints/parts, F frames, D state dimension, H image height,
W image width, K points sampled on a circle, N generic count.
"""

__version__ = "0.1.0"
