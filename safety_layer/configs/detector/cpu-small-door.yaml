# The door scene's detector: cpu-small-bowl's members on the whole scene camera (the bowl preset crops it
# to the table half; the door fills the view), and a sharpness threshold that 40 nominal episodes can
# certify (0.001 needs about 1,000 calibration frames). docs/door.md has the recording commands.
<<: !include cpu-small-bowl.yaml
camera_rois: {}
sharpness:
  camera_key: observation.images.wrist
  false_alarm_rate: 0.01
