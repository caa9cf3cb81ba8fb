//! Hardware-abstraction traits for the helicopter rig: encoder counts in, motor volts out
