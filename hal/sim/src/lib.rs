//! Simulated helicopter rig: the nonlinear plant behind the HAL trait
