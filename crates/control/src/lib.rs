//! Controllers and state estimators for the helicopter, fixed-size and allocation-free
