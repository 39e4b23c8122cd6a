# movo quickstart: train the paper's gated pose network on motion maps of synthetic indoor scenes.
#
#   movo fit --config examples/configs/quickstart.yaml
#
# Small images (48 x 80) and few sequences, so that 2 CPU cores finish in one to two minutes. Watch the
# training loss fall in the progress bar; after every epoch the validation sequences are chained into
# trajectories (ATE, RPE) and plotted. Everything goes to runs/quickstart/lightning_logs/version_N/:
#   metrics.csv                         losses and trajectory metrics per epoch
#   trajectory_plots/val_epoch=K_00.png top view of predicted vs ground-truth trajectory
#   trajectory_metrics/val_epoch=K.json per-sequence metrics
#   checkpoints/                        the best checkpoint (lowest val/loss), for movo test / export
seed_everything: 0
model:
  class_path: movo.lightning.VisualOdometryTask
  init_args:
    network: gated            # the paper's network: 6 gated convolutions, two 3-layer FC branches
    input: motion_maps        # 7 motion maps computed on the fly from exact flow + depth
    loss: mae                 # per-DoF L1; rotation terms weighted 50
    # optimizer / lr_scheduler: the paper's defaults (Adam amsgrad lr 1e-3; ReduceLROnPlateau 0.5 / 10)
data:
  class_path: movo.lightning.SyntheticDataModule
  init_args:
    scene: indoor
    image_size: [48, 80]    # also the network input size: model.input_size follows it
    train_sequences: 4
    val_sequences: 2
    test_sequences: 1
    sequence_length: 100
    stride: 2                 # the paper's DISCOMAN protocol: every second frame
    batch_size: 16
    cache_in_memory: true     # render each pair once, reuse it in later epochs
trainer:
  max_epochs: 6
  log_every_n_steps: 2
  default_root_dir: runs/quickstart
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val/loss
        save_last: true
trajectory_plots:
  max_sequences: 2
