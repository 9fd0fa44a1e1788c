# Track the shipped sample capture stick_trick with the human on 4 of the 8 views (cam0, cam2, cam4, cam6,
# 90 degrees apart), the other 4 held out, so that Eq. 7 stays a test on unseen views. As
# stick_trick_rig.yaml otherwise: contact states, Eq. 4-6, interpenetration, the stick rendered with the
# body; Eq. 3 is the mean over the 4 tracking views; no depth flips (a one-view device).
capture: ../sample_data/stick_trick
views:
  object: [cam0, cam1, cam2, cam3, cam4, cam5, cam6, cam7]   # the stick on all 8 views
  human: [cam0, cam2, cam4, cam6]                             # the human on 4 views
  heldout: auto                                               # Eq. 7 on the other 4
frames: {start: 0, stop: null}
object: {particles: 500, layers: 10}
human: {particles: 100, layers: 10, object_context: true,
        search: partitioned,           # trunk, then each limb (tracking/partition.py)
        refine: {steps: 5}}            # 5 Levenberg-Marquardt steps after each frame's annealing (README: Many views)
contact: {p_letgo: 0.01, threshold_mm: 100, slide_sigma_mm: 10}
init: {pose: groundtruth}           # or bootstrap: {} (no truth); shape: {} fits the radii (README: Many views)
output: ../runs/stick_trick_rig4.h5
compare: false                     # true adds the baseline on the same 4 views (twice the time)
seed: 0
