# KITTI odometry: the paper's protocol on real data. The dataset root is an argument:
#
#   movo fit --config examples/configs/kitti.yaml --data.root /path/to/kitti/odometry/dataset
#
# <root>/sequences/NN/image_2/*.png, calib.txt, <root>/poses/NN.txt (the KITTI odometry layout). Depth
# from stereo (SGBM on image_2 / image_3) unless depth_2/*.npy files exist; flow from OpenCV's DIS
# (needs the opencv extra), or precompute both once with `movo prepare` and add --data.cache <folder>.
# Split: the paper's (train 00, 01, 02, 08; validate 03-07, 10); the authors' code trained on 00, 02, 08,
# 09: --data.train_sequences "[00, 02, 08, 09]". Metrics: t_rel, r_rel (KITTI devkit), RMSE variant, ATE.
# Grayscale cameras: --data.camera 0 (or 1; stereo depth then pairs 0 with 1).
seed_everything: 0
model:
  class_path: movo.lightning.VisualOdometryTask
  init_args:
    network: gated
    input: motion_maps
    loss: mae
data:
  class_path: movo.lightning.KittiDataModule
  init_args:
    root: null               # required: --data.root
    train_sequences: ["00", "01", "02", "08"]
    val_sequences: ["03", "04", "05", "06", "07", "10"]
    test_sequences: ["09"]
    camera: 2                # 0, 1 grayscale; 2, 3 colour (left, right)
    flow: dis
    image_size: [96, 320]    # also the network input size: model.input_size follows it
    batch_size: 128
    num_workers: 2
trainer:
  max_epochs: 300            # StopOnLowLR ends the run first
  default_root_dir: runs/kitti
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val/loss
        save_last: true
