"""The hardware: the serial protocol, the host's link, the device's state machine, the virtual device, capture, upload and log import."""
