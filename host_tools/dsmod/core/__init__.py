"""The core: demonstrations, training (EM, K by the BIC elbow), GMM/GMR, the model, robot kinematics, the
controller, offline reproduction, shape measures, plots and the parameter blob. numpy/scipy only (matplotlib
for plots, imported when one is made): no LCM, no command line."""
