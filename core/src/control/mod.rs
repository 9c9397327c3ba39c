//! The Cartesian impedance controller and the actuation inversion.
