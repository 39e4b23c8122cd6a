# Synthetic indoor, hard (DISCOMAN protocol): `movo experiment run examples/experiments/indoor_hard.yaml`
name: indoor_hard
title: "Synthetic indoor, hard (DISCOMAN protocol)"
description: >-
  Home-robot motion in procedural rooms; every second frame (pairs t, t+2), 90x160 input, Huber loss, ATE / RPE_t / RPE_r of the test sequences.
benchmark:
  scene: indoor
  image_size: [90, 160]
  stride: 2          # every second frame, as in the DISCOMAN protocol
  step: 2
  sequence_length: 201
  splits:            # fixed sequence seeds: the scenes, trajectories and noise follow from them
    train: {seed: 21000, num_sequences: 24}
    val: {seed: 22000, num_sequences: 3}
    test: {seed: 23000, num_sequences: 6}
  depth_noise: 0.01   # sigma = 0.01 * depth^2 m (Kinect-like, 4 x the easy table)
  depth_holes: 0.15   # 15 % of the depth map missing, in 4x4 blocks
  moving_objects: 3   # furniture sliding along the walls
  brightness: 0.15    # per-frame gain / bias changes, which the flow estimator must cope with
  flow: {estimator: dis, params: {preset: fast}}   # coarser DIS: noisier flow
protocol:
  loss: huber
  huber_delta: 1.0
  rotation_weight: 50.0
  translation_weight: 1.0
  metrics: [ate, rpe_t, rpe_r]
  success: {max_ate_fraction: 0.2}   # a sequence is tracked when its ATE is at most 20 % of its length
training:
  # The paper's schedule: Adam (AMSGrad) lr 1e-3, batch 128, lr x 0.5 after 10 stalled epochs, stop below
  # 1e-5 (about 100 epochs); 3 seeds per trained configuration.
  seeds: [0, 1, 2]
  max_epochs: 100
  batch_size: 128
  lr: 1.0e-3
  lr_factor: 0.5
  lr_patience: 10
  min_lr: 1.0e-5
configurations:
  # The paper's network (gated convolutions) on the four inputs (claim a).
  - {name: gated_flow, label: "Gated, flow (2 ch)", network: gated, input: flow}
  - {name: gated_flow_disparity, label: "Gated, flow + disparity (3 ch)", network: gated, input: flow_disparity}
  - {name: gated_motion_maps, label: "Gated, motion maps (7 ch)", network: gated, input: motion_maps}
  - {name: gated_motion_maps_4, label: "Gated, motion maps (4 ch)", network: gated, input: motion_maps_4}
  # Fixes for the motion maps' input scale (docs/RESULTS.md): singular pixels of t_z|x, t_z|y and r_z
  # (|x'|, |y'| < eps) set to 0 with eps = 0.1 instead of 1e-3; then every channel brought to unit RMS by
  # constant factors, 1 / RMS over the preliminary indoor training split rounded (examples/experiments/
  # input_scales.py).
  - {name: gated_motion_maps_eps, label: "Gated, motion maps (7 ch), eps 0.1", network: gated,
     input: motion_maps, input_kwargs: {eps: 0.1}}
  - {name: gated_motion_maps_scaled, label: "Gated, motion maps (7 ch), eps 0.1, unit RMS", network: gated,
     input: motion_maps, input_kwargs: {eps: 0.1, scale: [5, 35, 1.7, 8.6, 130, 22, 12]}}
  # Control for the unit-RMS fix: the same constant per-channel scaling for flow (1 / RMS over the
  # 90x160 'medium' training split of the indoor table, rounded).
  - {name: gated_flow_scaled, label: "Gated, flow (2 ch), unit RMS", network: gated, input: flow,
     input_kwargs: {scale: [0.18, 1.1]}}
  # Ablation: the same network with plain convolutions.
  - {name: plain_flow, label: "Plain, flow (2 ch)", network: plain, input: flow}
  - {name: plain_flow_disparity, label: "Plain, flow + disparity (3 ch)", network: plain, input: flow_disparity}
  - {name: plain_motion_maps, label: "Plain, motion maps (7 ch)", network: plain, input: motion_maps}
  - {name: plain_motion_maps_4, label: "Plain, motion maps (4 ch)", network: plain, input: motion_maps_4}
  # Learnable baselines (claim b).
  - {name: lsvo, label: "LS-VO (flow)", network: lsvo, input: flow}
  - {name: 3dflow, label: "3D-Flow (flow + depth flow)", network: 3dflow, input: flow_depth_flow}
  - {name: rtn, label: "RTN (RGB-D + grids)", network: rtn, input: rgbd}
  # Classical reference (claim c): robust least squares on the same flow and depth, no training.
  - {name: least_squares, label: "Least squares (Huber IRLS, no training)", network: least_squares,
     network_kwargs: {sample_stride: 1, tolerance: 1.0e-10}}
profiles:
  # CI: tiny images, one seed, two optimisation steps, one short sequence per split.
  smoke:
    benchmark:
      image_size: [24, 40]
      sequence_length: 5
      splits:
        train: {seed: 21000, num_sequences: 1}
        val: {seed: 22000, num_sequences: 1}
        test: {seed: 23000, num_sequences: 1}
    training: {seeds: [0], max_epochs: 1, max_steps: 2, batch_size: 1, lr_patience: 0}
  # Scaled-down preliminary run for a 2-core CPU (see docs/RESULTS.md).
  preliminary:
    benchmark:
      image_size: [45, 80]
      sequence_length: 61
      splits:
        train: {seed: 21000, num_sequences: 8}
        val: {seed: 22000, num_sequences: 1}
        test: {seed: 23000, num_sequences: 2}
    training: {seeds: [0, 1, 2], max_epochs: 15, batch_size: 16, lr_patience: 3}
  # The protocol's 90x160 input with a CPU-sized data set and schedule, and 8 test sequences for the
  # success rate (see docs/RESULTS.md).
  medium:
    benchmark:
      image_size: [90, 160]
      sequence_length: 61
      splits:
        train: {seed: 21000, num_sequences: 12}
        val: {seed: 22000, num_sequences: 1}
        test: {seed: 23000, num_sequences: 8}
    training: {seeds: [0, 1, 2], max_epochs: 10, batch_size: 16, lr_patience: 3}
