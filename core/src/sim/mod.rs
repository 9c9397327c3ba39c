//! Simulation: the robot plant, the operational workspace, the simulated participant.
