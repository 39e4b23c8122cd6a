# Synthetic hand-held RGB-D, for networks meant for real hand-held cameras (TUM RGB-D-like):
#   movo experiment run examples/experiments/transfer/handheld.yaml --profile ship
#   movo experiment real examples/experiments/transfer/handheld.yaml --profile ship --dataset tum --root PATH
# Not a paper protocol: every frame (pairs t, t+1) at 30 Hz, the "handheld" scene (a person's camera
# turning about all three axes, up to 100 deg/s and 1 m/s), a Kinect's focal length over the image width
# (fx = 0.82 W) at a 4:3 input, and the sensor's published figures (docs/data_synthetic.md): depth noise
# 1.5e-3 z^2 m, 2 % holes, brightness and white-balance changes of auto exposure, motion blur of half the
# frame interval. Flow from OpenCV DIS on the rendered (blurred) images, as on real frames.
name: handheld
title: "Synthetic hand-held RGB-D (Kinect-like)"
description: >-
  Hand-held camera motion in procedural rooms, every frame at 30 Hz, 96x128 input, Huber loss, ATE / RPE_t / RPE_r of the test sequences.
benchmark:
  scene: handheld
  image_size: [96, 128]
  stride: 1
  step: 1
  sequence_length: 151
  splits:
    train: {seed: 51000, num_sequences: 24}
    val: {seed: 52000, num_sequences: 2}
    test: {seed: 53000, num_sequences: 4}
  depth_noise: 0.0015
  depth_holes: 0.02
  moving_objects: 0
  brightness: 0.05
  white_balance: 0.02
  motion_blur: 0.5
  flow: {estimator: dis, params: {preset: medium}}
protocol:
  loss: huber
  huber_delta: 1.0
  rotation_weight: 50.0
  translation_weight: 1.0
  metrics: [ate, rpe_t, rpe_r]
  success: {max_ate_fraction: 0.2}
training:
  seeds: [0, 1, 2]
  max_epochs: 30
  batch_size: 32
  lr: 1.0e-3
  lr_factor: 0.5
  lr_patience: 3
  min_lr: 1.0e-5
configurations:
  - {name: gated_flow, label: "Gated, flow (2 ch)", network: gated, input: flow}
  - {name: gated_motion_maps, label: "Gated, motion maps (7 ch)", network: gated, input: motion_maps}
  - {name: least_squares, label: "Least squares (Huber IRLS, no training)", network: least_squares,
     network_kwargs: {sample_stride: 1, tolerance: 1.0e-10}}
profiles:
  smoke:
    benchmark:
      image_size: [24, 32]
      sequence_length: 5
      splits:
        train: {seed: 51000, num_sequences: 1}
        val: {seed: 52000, num_sequences: 1}
        test: {seed: 53000, num_sequences: 1}
    training: {seeds: [0], max_epochs: 1, max_steps: 2, batch_size: 1, lr_patience: 0}
  # What fits about an hour of one CPU core per network: 12 training sequences (1800 pairs), one seed.
  ship:
    benchmark:
      splits:
        train: {seed: 51000, num_sequences: 12}
        val: {seed: 52000, num_sequences: 1}
        test: {seed: 53000, num_sequences: 3}
    training: {seeds: [0], max_epochs: 12, batch_size: 32}
