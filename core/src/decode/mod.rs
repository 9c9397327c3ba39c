//! EEG decoding: ICA, log-power and covariance features, LDA, the Riemannian tangent space,
//! training, cross-validation, metrics, ERD/ERS, the streaming decoder and pseudo-online
//! evaluation.
//!
//! The flow the Engine uses:
//! 1. [`train()`] — calibration recordings ([`TrainingRecording`]: 3 derivations at the decoder's
//!    rate, or raw channels via [`TrainingRecording::from_channels`]) plus [`Cue`]s and a
//!    [`DecoderConfig`] → a [`TrainedDecoder`] (versioned, serde) and a [`TrainingReport`]
//!    (both CV reports, metrics, ERD/ERS curves, ICA components with flags, the pipeline
//!    choice; serde). Pipelines: [`pipeline`] (paper, shrinkage, Riemannian — [`riemann`]).
//! 2. [`StreamingDecoder::new`] on the model; [`StreamingDecoder::push`] per EEG chunk →
//!    one [`DecodedWindow`] per hop with both classifiers' [`ClassifierOutput`]s.
//!
//! The front end on its own is [`crate::dsp::FeatureExtractor`].
//!
//! **Invariants:** pure and deterministic (seeded ICA); the online decoder and the trainer run
//! the same front-end code, so training features are exactly the features seen online.

pub mod classifier;
pub mod crossval;
pub mod erds;
pub mod ica;
pub mod lda;
pub mod metrics;
pub mod model;
pub mod online;
pub mod pipeline;
pub mod riemann;
pub mod stream;
pub mod train;

pub use crate::experiment::graz::CueClass;
pub use classifier::Classifier;
pub use crossval::{OpenVibeCv, TrialwiseCv};
pub use erds::{ErdsConfig, ErdsSeries};
pub use ica::{ArtifactFlag, ComponentReport, FastIca};
pub use lda::{Class, ClassPrior, ClassifierOutput, FitError, Lda, LdaKind, LdaSpec};
pub use metrics::{BinaryMetrics, ChanceLevel};
pub use model::{
    ClassifierModel, IcaModel, MODEL_FORMAT, MODEL_VERSION, ModelError, TrainedDecoder,
};
pub use online::{AcrossRunsReport, OnlineReport, across_runs, pseudo_online};
pub use pipeline::{
    CandidateReport, PipelineChoice, PipelineKind, PipelineReport, SelectionReport,
};
pub use riemann::{Mdm, TangentSpace};
pub use stream::{DecodeError, DecodedWindow, StreamingDecoder};
pub use train::{
    ClassifierReport, Cue, CvConfig, DecoderConfig, EpochConfig, ErdsCurve, IcaConfig, IcaRemoval,
    IcaReport, RecordingSummary, TrainError, TrainingRecording, TrainingReport, TrialFeatures,
    pipeline_front_end, train, trial_features,
};
