"""The experiment: the one hot loop, scenarios, run directories and logs."""
