//! The planar HSA robot: parameters, kinematics, dynamics, actuation (see `shared/spec/hsa-model.md`).
