//! Simulation: the robot plant, the operational workspace, the simulated participant.

pub mod participant;

pub mod participant;
