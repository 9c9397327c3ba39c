//! Dynamixel protocol 2.0: a pure codec ([`codec`]), the register map ([`control_table`]), a
//! blocking bus master ([`bus`]), the robot's four servos as a [`crate::motor::MotorBus`]
//! ([`motors`]) and a servo emulator on a pseudo-terminal ([`emulator`]).

pub mod bus;
pub mod codec;
pub mod control_table;
pub mod emulator;
pub mod motors;

pub use motors::{
    Calibration, DynamixelConfig, DynamixelMotors, StartInfo, ZeroSource, spawn_dynamixel,
    spawn_dynamixel_on_port,
};
