"""Synthetic captures with ground truth: the paper's scenarios (:mod:`.scenarios`), any mocap clip
and the pick-up (:mod:`.motion`), the segmentation-noise model of their masks (:mod:`.masks`), the hand sequences (:mod:`.hand`) and the
writer of capture folders (:mod:`.writer`).

Layer 7: may import the layers below it (core, models, render, tracking, io, init).
"""
