"""The core: demonstrations, training (EM + BIC), GMM/GMR, the model, robot kinematics, the controller,
offline reproduction, shape measures and the parameter blob. numpy/scipy only: no LCM, no command line."""
