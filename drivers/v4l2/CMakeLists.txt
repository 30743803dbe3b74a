# v4l2 driver
