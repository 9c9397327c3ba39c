//! Which of the two classifiers: the one name every layer uses for it (the calibration run that
//! trains it, the OpenViBE stream that carries it, the training report that scores it).

/// The imagery classifier (right-hand imagery vs rest: the attractor's direction) or the jaw
/// classifier (clench vs relax: the axis switch).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum Classifier {
    /// Right-hand motor imagery vs rest (cues: right arrow / left arrow).
    Imagery,
    /// Jaw clench vs relax.
    Jaw,
}

impl Classifier {
    /// `imagery` or `jaw`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Imagery => "imagery",
            Self::Jaw => "jaw",
        }
    }
}

impl std::fmt::Display for Classifier {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}
