//! State estimation from measurements: causal Savitzky–Golay derivatives for motion capture.
