# ROS 2 parameter file of the force_controller node (ros2 run force_controller force_controller
# --ros-args --params-file config/force_controller.yaml). Every law's gains default to the
# paper's Table I through the law's schema (src/force_controller/force_controller/<law>.py);
# set a value here only to depart from it, e.g. aitsmfc: {sigma2: 400.0}.
force_controller:
  ros__parameters:
    # pi | mb_itsmfc | mf_itsmfc | aitsmfc (the paper's), cs_itsmfc (ours: docs/fifth-law.md)
    law: aitsmfc
    enabled: true
    # A stage identification run (docs/hardware.md, step 6): a voltage file to play instead of the
    # law while enabled (python -m force_analysis.identify --write-excitation FILE); '' = the law.
    excitation_file: ''
    # force_controller/view: one message per 1/rate_hz of sample time with the step's inputs and
    # outputs, for viewers (the live view) that should not read the 1 kHz streams; 0 = off.
    view:
      rate_hz: 50.0
