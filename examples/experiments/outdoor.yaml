# Synthetic outdoor (KITTI protocol): `movo experiment run examples/experiments/outdoor.yaml`
name: outdoor
title: "Synthetic outdoor (KITTI protocol)"
description: >-
  Driving on procedural streets at 10 Hz; consecutive pairs, 96x320 input, MAE loss, KITTI t_rel / r_rel over 100..800 m, their RMSE variant and ATE of the test sequences.
benchmark:
  scene: outdoor
  image_size: [96, 320]
  stride: 1
  step: 1
  sequence_length: 401
  splits:
    train: {seed: 31000, num_sequences: 16}
    val: {seed: 32000, num_sequences: 3}
    test: {seed: 33000, num_sequences: 4}
  depth_noise: 0.005   # sigma = 0.005 * depth^2 m: stereo with 0.5 px disparity error at f*b ~ 100 px m
  depth_holes: 0.05
  moving_objects: 0
  brightness: 0.0
  flow: {estimator: dis, params: {preset: medium}}
protocol:
  loss: mae
  rotation_weight: 50.0
  translation_weight: 1.0
  metrics: [t_rel, r_rel, t_rel_rmse, r_rel_rmse, ate]
  success: {max_ate_fraction: 0.2}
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
  # Fixes for the motion maps' input scale (docs/RESULTS.md): singular pixels (|x'|, |y'| < 0.1) set to
  # 0, every channel brought to unit RMS by constant factors (1 / RMS over the 'preliminary' outdoor
  # training split, rounded; examples/experiments/input_scales.py); and the same scaling for flow.
  - {name: gated_motion_maps_scaled, label: "Gated, motion maps (7 ch), eps 0.1, unit RMS", network: gated,
     input: motion_maps, input_kwargs: {eps: 0.1, scale: [2.1, 7.7, 0.9, 1.5, 93, 35, 48]}}
  - {name: gated_flow_scaled, label: "Gated, flow (2 ch), unit RMS", network: gated, input: flow,
     input_kwargs: {scale: [0.26, 0.97]}}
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
      image_size: [32, 64]
      sequence_length: 4
      splits:
        train: {seed: 31000, num_sequences: 1}
        val: {seed: 32000, num_sequences: 1}
        test: {seed: 33000, num_sequences: 1}
    training: {seeds: [0], max_epochs: 1, max_steps: 2, batch_size: 1, lr_patience: 0}
  preliminary:
    benchmark:
      image_size: [48, 160]
      sequence_length: 121
      splits:
        train: {seed: 31000, num_sequences: 6}
        val: {seed: 32000, num_sequences: 1}
        test: {seed: 33000, num_sequences: 2}
    training: {seeds: [0, 1, 2], max_epochs: 15, batch_size: 16, lr_patience: 3}
  # The protocol's 96x320 input with the 'preliminary' sequences and schedule (see docs/RESULTS.md).
  medium:
    benchmark:
      image_size: [96, 320]
      sequence_length: 121
      splits:
        train: {seed: 31000, num_sequences: 6}
        val: {seed: 32000, num_sequences: 1}
        test: {seed: 33000, num_sequences: 2}
    training: {seeds: [0, 1, 2], max_epochs: 15, batch_size: 16, lr_patience: 3}
