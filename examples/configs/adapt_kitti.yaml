# Adapt a synthetic-only pose network to your own stereo driving footage without ground truth: the
# photometric loss of frame t reconstructed from frame t+1 through StereoSGBM depth and the predicted
# pose (movo.nn.PhotometricLoss). The root and the trained checkpoint are arguments:
#
#   movo fit --config examples/configs/adapt_kitti.yaml --data.root /path/to/kitti_odom_01_000000-000050 \
#       --model.init_checkpoint runs/outdoor_preliminary/gated_flow/seed0/checkpoints/best.ckpt
#
# Settings of the synthetic outdoor table (gated network on DIS flow, 48x160, pairs (t, t+1)), so that
# its checkpoints load. Adaptation on frames 0-35 of the KITTI 01 excerpt (camera 0, depth from
# StereoSGBM on the stereo pair); the test split holds frames 36-50, where trajectory metrics are
# computed. See docs/adaptation.md.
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
  class_path: movo.lightning.KittiDataModule
  init_args:
    root: null               # required: --data.root
    train_sequences: [kitti_odom_01_000000-000050]
    val_sequences: [kitti_odom_01_000000-000050]
    test_sequences: [kitti_odom_01_000000-000050]
    frames: {train: [0, 35], val: [0, 35], test: [36, 50]}
    camera: 0
    depth: stereo
    flow: dis
    flow_kwargs: {preset: medium}
    image_size: [48, 160]    # also the network input size: model.input_size follows it
    stride: 1
    batch_size: 8
trainer:
  max_epochs: 10
  default_root_dir: runs/adapt_kitti
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val/loss    # the photometric loss of the adaptation frames
        save_last: true
