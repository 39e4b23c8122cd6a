# The paper's KITTI protocol on movo's synthetic outdoor (driving) scenes.
#
#   movo fit --config examples/configs/kitti_like.yaml
#
# 96 x 320 input, the 7 motion maps, per-DoF MAE loss (rotation weight 50), batch 128, Adam (amsgrad)
# lr 1e-3, lr x 0.5 after 10 epochs without a better val/loss, stop when lr < 1e-5. Metrics: KITTI t_rel
# (%) and r_rel (deg/100 m) over 100..800 m segments (sequences are long enough), their RMSE variant, ATE.
seed_everything: 0
model:
  class_path: movo.lightning.VisualOdometryTask
  init_args:
    network: gated
    input: motion_maps
    loss: mae
    rotation_weight: 50.0
    translation_weight: 1.0
data:
  class_path: movo.lightning.SyntheticDataModule
  init_args:
    scene: outdoor
    image_size: [96, 320]    # also the network input size: model.input_size follows it
    train_sequences: 32
    val_sequences: 4
    test_sequences: 4
    sequence_length: 1000    # 10 fps at up to 15 m/s: long enough for 800 m segments
    batch_size: 128
    num_workers: 2
trainer:
  max_epochs: 300            # StopOnLowLR ends the run first
  default_root_dir: runs/kitti_like
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val/loss
        save_last: true
stop_on_low_lr:
  min_lr: 1.0e-05
