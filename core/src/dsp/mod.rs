//! Streaming signal processing for EEG: notch, Butterworth filter bank, resampling, derivations.
