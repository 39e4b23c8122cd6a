# The paper's DISCOMAN protocol on movo's synthetic indoor scenes (DISCOMAN stands in: home-robot motion).
#
#   movo fit --config examples/configs/discoman_like.yaml
#
# Every second frame (stride 2), 90 x 160 input, the 4 motion maps t_x, t_y, r_x, r_y the paper used on
# DISCOMAN, Huber loss, batch 128, Adam (amsgrad) lr 1e-3, lr x 0.5 after 10 epochs without a better
# val/loss, stop when lr < 1e-5 (about 100 epochs). Metrics: RPE (m, deg) and ATE per validation sequence.
# Hours on a CPU; use --trainer.accelerator gpu where there is one. Repeat with --seed_everything 1..4
# for the paper's mean +- std over 5 seeds.
seed_everything: 0
model:
  class_path: movo.lightning.VisualOdometryTask
  init_args:
    network: gated
    input: motion_maps_4
    loss: huber
    huber_delta: 1.0
    rotation_weight: 50.0
    translation_weight: 1.0
data:
  class_path: movo.lightning.SyntheticDataModule
  init_args:
    scene: indoor
    image_size: [90, 160]    # also the network input size: model.input_size follows it
    train_sequences: 64
    val_sequences: 8
    test_sequences: 8
    sequence_length: 200
    stride: 2
    batch_size: 128
    num_workers: 2
trainer:
  max_epochs: 300            # StopOnLowLR ends the run first
  default_root_dir: runs/discoman_like
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val/loss
        save_last: true
stop_on_low_lr:
  min_lr: 1.0e-05
