# Track the shipped sample capture grasp with the human on ALL 8 views (multi-view mode, not the
# paper's one view): contact states, Eq. 4-6, interpenetration and the stick rendered with the body
# as in grasp.yaml; Eq. 3 is the mean 1 - IoU over the 8 views; no depth flips (a one-view device).
# Every view is tracked, so none is held out: Eq. 7 is the mean over the tracking views and is
# labelled "not held out" (eq7_heldout: false). grasp_rig4.yaml keeps 4 views held out.
capture: ../sample_data/grasp
views:
  object: [cam0, cam1, cam2, cam3, cam4, cam5, cam6, cam7]   # the stick on all 8 views
  human: all                                                  # the human on every calibrated view
  heldout: none                                               # nothing left to hold out
frames: {start: 0, stop: null}
object: {particles: 500, layers: 10}
human: {particles: 100, layers: 10, object_context: true,
        refine: {steps: 5}}            # 5 Levenberg-Marquardt steps after each frame's annealing (README: Many views)
contact: {p_letgo: 0.01, threshold_mm: 100, slide_sigma_mm: 10}
init: {pose: groundtruth}           # or bootstrap: {} (no truth); shape: {} fits the radii (README: Many views)
output: ../runs/grasp_rig.h5
compare: false                     # true adds the baseline on the same 8 views (twice the time)
seed: 0
