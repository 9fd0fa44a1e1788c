# A body40 motion model for more than walking (issue 16, item 7): Eq. 2's diagonal C learned from ALL
# 18 DeepMimic clips in ../shared/mocap/deepmimic/ (walks, turns, run, jump, kick, punch, two dances,
# spin, spinkick, backflip, cartwheel, roll, crawl, both getups). Select it per run with
#   human: {motion_model: ../configs/motion_body40_all.yaml}    (or --set human.motion_model=configs/motion_body40_all.yaml)
# It is NOT the default (configs/motion_body40.yaml, walks + run): changing the default changes the
# paper-reproduction figures; see the README ("A motion model for more than walking") for its measured effect.
#
# --max-step-deg 45 leaves out the angle increments over 45 deg/frame: Euler-branch jumps of the
# retargeting (a shoulder raised overhead in dance_a/b and punch, the root near its gimbal
# singularity in crawl, spin, roll and the getups: 77-178 deg in one frame while the body barely
# moves), 122 of the 1109 x 37 angle increments (tracking/motion.py, representation_jumps). Kept: the real
# fast motion (backflip root rotation ~17-24 deg/frame, kicks, jumps). Pooled over increments, so the
# long clips (getups, crawl, dance_b, cartwheel) weigh most: against the default, root rotation
# 3.5-5.7 deg/frame (default 1.0-1.9), root height 20.8 mm (9.8), shoulders 4.4-7.3 deg (1.3-5.5),
# torso 1.4-1.8 deg (0.6-1.2), root x/y 23.7 mm (37.8: many clips stay in place).
#
# Regenerate, from the repository root (it rewrites the whole file: put this block back on top):
#   hoitrack learn-motion ../shared/mocap/deepmimic/0walk_forward.txt ../shared/mocap/deepmimic/humanoid3d_backflip.txt ../shared/mocap/deepmimic/humanoid3d_cartwheel.txt ../shared/mocap/deepmimic/humanoid3d_crawl.txt ../shared/mocap/deepmimic/humanoid3d_dance_a.txt ../shared/mocap/deepmimic/humanoid3d_dance_b.txt ../shared/mocap/deepmimic/humanoid3d_getup_facedown.txt ../shared/mocap/deepmimic/humanoid3d_getup_faceup.txt ../shared/mocap/deepmimic/humanoid3d_jump.txt ../shared/mocap/deepmimic/humanoid3d_kick.txt ../shared/mocap/deepmimic/humanoid3d_punch.txt ../shared/mocap/deepmimic/humanoid3d_roll.txt ../shared/mocap/deepmimic/humanoid3d_run.txt ../shared/mocap/deepmimic/humanoid3d_spin.txt ../shared/mocap/deepmimic/humanoid3d_spinkick.txt ../shared/mocap/deepmimic/humanoid3d_walk.txt ../shared/mocap/deepmimic/turn_left0.txt ../shared/mocap/deepmimic/turn_right0.txt -o configs/motion_body40_all.yaml --fps 30 --max-step-deg 45 --overwrite
# tests/test_motion.py checks that this file equals what that command writes.
#
# body40 motion model: Eq. 2 of Kjellstrom et al. 2010, alpha_t = alpha_(t-1) + nu, nu ~ N(0, C),
# C diagonal. std: sqrt(C) per frame at fps, degrees (_deg) and mm (_mm); at another rate f it is
# std * sqrt(fps / f). floored: parameters that move in no clip (their std is the floor rule's).
# command: hoitrack learn-motion ../shared/mocap/deepmimic/0walk_forward.txt ../shared/mocap/deepmimic/humanoid3d_backflip.txt ../shared/mocap/deepmimic/humanoid3d_cartwheel.txt ../shared/mocap/deepmimic/humanoid3d_crawl.txt ../shared/mocap/deepmimic/humanoid3d_dance_a.txt ../shared/mocap/deepmimic/humanoid3d_dance_b.txt ../shared/mocap/deepmimic/humanoid3d_getup_facedown.txt ../shared/mocap/deepmimic/humanoid3d_getup_faceup.txt ../shared/mocap/deepmimic/humanoid3d_jump.txt ../shared/mocap/deepmimic/humanoid3d_kick.txt ../shared/mocap/deepmimic/humanoid3d_punch.txt ../shared/mocap/deepmimic/humanoid3d_roll.txt ../shared/mocap/deepmimic/humanoid3d_run.txt ../shared/mocap/deepmimic/humanoid3d_spin.txt ../shared/mocap/deepmimic/humanoid3d_spinkick.txt ../shared/mocap/deepmimic/humanoid3d_walk.txt ../shared/mocap/deepmimic/turn_left0.txt ../shared/mocap/deepmimic/turn_right0.txt -o configs/motion_body40_all.yaml --fps 30 --max-step-deg 45 --overwrite
model: body40
fps: 30.0
std:
  root_x_mm: 23.71169681963023
  root_y_mm: 23.71169681963023
  root_z_mm: 20.75417011012864
  root_yaw_deg: 5.6503330646150225
  root_pitch_deg: 3.4464836778495203
  root_roll_deg: 4.732238642364624
  torso_flex_deg: 1.7884792793250102
  torso_lateral_deg: 1.8062600073779478
  torso_twist_deg: 1.3956440220295119
  head_flex_deg: 1.8536437273057484
  head_lateral_deg: 1.34652247464115
  head_twist_deg: 2.312596547637105
  l_clavicle_elev_deg: 2.1415409389888085
  l_clavicle_protract_deg: 2.1415409389888085
  l_shoulder_flex_deg: 7.0792268939764265
  l_shoulder_abd_deg: 4.413571569342418
  l_shoulder_twist_deg: 6.908667974826317
  l_elbow_flex_deg: 4.664650375635325
  l_forearm_twist_deg: 2.1415409389888085
  l_wrist_flex_deg: 2.1415409389888085
  r_clavicle_elev_deg: 2.1415409389888085
  r_clavicle_protract_deg: 2.1415409389888085
  r_shoulder_flex_deg: 7.085855173700404
  r_shoulder_abd_deg: 4.912715324675783
  r_shoulder_twist_deg: 7.25448434606492
  r_elbow_flex_deg: 4.461891917074672
  r_forearm_twist_deg: 2.1415409389888085
  r_wrist_flex_deg: 2.1415409389888085
  l_hip_flex_deg: 5.37090256847466
  l_hip_abd_deg: 2.403836391416866
  l_hip_twist_deg: 3.275629732206903
  l_knee_flex_deg: 6.392117739018127
  l_ankle_flex_deg: 4.219697181794483
  l_ankle_adduct_deg: 2.972622438025506
  r_hip_flex_deg: 5.513744506479163
  r_hip_abd_deg: 2.3415695620644246
  r_hip_twist_deg: 3.622542572694671
  r_knee_flex_deg: 6.722049406711476
  r_ankle_flex_deg: 4.34646657416075
  r_ankle_adduct_deg: 3.411025834189328
clips:
- name: 0walk_forward
  frames: 38
  fps: 30.0
- name: humanoid3d_backflip
  frames: 29
  fps: 16.0
- name: humanoid3d_cartwheel
  frames: 164
  fps: 60.00240009600384
- name: humanoid3d_crawl
  frames: 177
  fps: 60.00240009600384
- name: humanoid3d_dance_a
  frames: 98
  fps: 60.002397575802334
- name: humanoid3d_dance_b
  frames: 153
  fps: 60.002397575802334
- name: humanoid3d_getup_facedown
  frames: 183
  fps: 60.002397575802334
- name: humanoid3d_getup_faceup
  frames: 227
  fps: 60.002397575802334
- name: humanoid3d_jump
  frames: 107
  fps: 60.002397575802334
- name: humanoid3d_kick
  frames: 47
  fps: 30.00002865002736
- name: humanoid3d_punch
  frames: 65
  fps: 30.00002865002736
- name: humanoid3d_roll
  frames: 121
  fps: 60.00240009600384
- name: humanoid3d_run
  frames: 25
  fps: 30.00120004800192
- name: humanoid3d_spin
  frames: 107
  fps: 23.999808001535985
- name: humanoid3d_spinkick
  frames: 78
  fps: 60.00240009600384
- name: humanoid3d_walk
  frames: 39
  fps: 30.00120004800192
- name: turn_left0
  frames: 38
  fps: 30.0
- name: turn_right0
  frames: 38
  fps: 30.0
floored:
- l_clavicle_elev
- l_clavicle_protract
- l_forearm_twist
- l_wrist_flex
- r_clavicle_elev
- r_clavicle_protract
- r_forearm_twist
- r_wrist_flex
learned_with:
  root_translation_rule: horizontal
  floor_fraction: 0.5
  min_std_deg: 0.1
