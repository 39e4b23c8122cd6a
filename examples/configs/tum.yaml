# TUM RGB-D: Kinect depth, mocap ground truth, flow from OpenCV's DIS. The root is an argument:
#
#   movo fit --config examples/configs/tum.yaml --data.root /path/to/tum \
#       --data.train_sequences "[rgbd_dataset_freiburg1_desk, rgbd_dataset_freiburg1_room]" \
#       --data.val_sequences "[rgbd_dataset_freiburg1_xyz]"
#
# <root>/<sequence>/rgb.txt, depth.txt, groundtruth.txt (the TUM layout; the camera comes from the folder
# name). 96 x 128 keeps the 4:3 aspect ratio. Metrics: RPE (m, deg) and ATE per validation sequence.
seed_everything: 0
model:
  class_path: movo.lightning.VisualOdometryTask
  init_args:
    network: gated
    input: motion_maps
    loss: huber
data:
  class_path: movo.lightning.TumDataModule
  init_args:
    root: null               # required: --data.root
    train_sequences: []
    val_sequences: []
    test_sequences: []
    flow: dis
    image_size: [96, 128]    # also the network input size: model.input_size follows it
    batch_size: 32
    num_workers: 2
trainer:
  max_epochs: 300            # StopOnLowLR ends the run first
  default_root_dir: runs/tum
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val/loss
        save_last: true
