"""The IMU: the MAX21100 model and its filters, the ground truth it is judged by, Allan deviation, calibration from static poses."""
