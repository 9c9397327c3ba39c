//! EEG decoding: ICA, log-power features, LDA, training, cross-validation, metrics, ERD/ERS.
