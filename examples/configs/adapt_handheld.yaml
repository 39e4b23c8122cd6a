# Adapt movo's shipped hand-held network (handheld_gated_flow, docs/transfer.md) to your own RGB-D
# footage without ground truth: the photometric loss of frame t reconstructed from frame t+1 through the
# sensor depth and the predicted pose (movo.nn.PhotometricLoss). Only the root is an argument:
#
#   movo fit --config examples/configs/adapt_handheld.yaml --data.root /path/to/tum
#
# The shipped model's settings (gated network on DIS flow, 96x128, pairs (t, t+1)), so that its weights
# load by name. Adaptation on the first 150 frames of fr1/rpy (their ground truth is not needed); the
# test split holds the last 50 frames, where trajectory metrics are computed (the sequence has ground
# truth). For another sequence set data.train_sequences / val_sequences / test_sequences and
# data.frames; without ground truth anywhere, drop the test split. See docs/adaptation.md.
seed_everything: 0
model:
  class_path: movo.lightning.VisualOdometryTask
  init_args:
    network: gated
    input: flow
    loss: photometric
    photometric_kwargs: {alpha: 0.85, auto_mask: true}
    init_checkpoint: handheld_gated_flow   # a shipped model, by name (movo.models)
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
    image_size: [96, 128]    # the shipped model's input size: model.input_size follows it
    stride: 1
    batch_size: 8
trainer:
  max_epochs: 10
  default_root_dir: runs/adapt_handheld
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val/loss    # the photometric loss of the adaptation frames
        save_last: true
