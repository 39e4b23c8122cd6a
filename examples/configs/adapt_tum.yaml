# Adapt a synthetic-only pose network to your own RGB-D footage without ground truth: the photometric
# loss of frame t reconstructed from frame t+2 through the Kinect depth and the predicted pose
# (movo.nn.PhotometricLoss). The root and the trained checkpoint are arguments:
#
#   movo fit --config examples/configs/adapt_tum.yaml --data.root /path/to/tum \
#       --model.init_checkpoint runs/indoor_medium/gated_flow/seed0/checkpoints/best.ckpt
#
# Settings of the synthetic indoor table (gated network on DIS flow, 90x160, pairs (t, t+2)), so that its
# checkpoints load. Adaptation on the first 150 frames of fr1/rpy (their ground truth is not needed);
# the test split holds the last 50 frames, where trajectory metrics are computed (the sequence has
# ground truth). Without ground truth anywhere, drop the test split: validation then logs the
# photometric loss only. See docs/adaptation.md.
seed_everything: 0
model:
  class_path: movo.lightning.VisualOdometryTask
  init_args:
    network: gated
    input: flow
    loss: photometric
    photometric_kwargs: {alpha: 0.85, auto_mask: true}
    init_checkpoint: null    # a trained checkpoint: --model.init_checkpoint
    optimizer:
      class_path: torch.optim.Adam
      init_args: {lr: 0.001, amsgrad: true}
    lr_scheduler: null
data:
  class_path: movo.lightning.TumDataModule
  init_args:
    root: null               # required: --data.root
    train_sequences: [rgbd_dataset_freiburg1_rpy_200frames]
    val_sequences: [rgbd_dataset_freiburg1_rpy_200frames]
    test_sequences: [rgbd_dataset_freiburg1_rpy_200frames]
    frames: {train: [0, 149], val: [0, 149], test: [150, 199]}
    flow: dis
    flow_kwargs: {preset: medium}
    image_size: [90, 160]    # also the network input size: model.input_size follows it
    stride: 2
    batch_size: 8
trainer:
  max_epochs: 10
  default_root_dir: runs/adapt_tum
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val/loss    # the photometric loss of the adaptation frames
        save_last: true
