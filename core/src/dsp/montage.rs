//! Bipolar derivations (e.g. FC3−CP3) from named channels.
//!
//! Channel labels are matched after [`normalize_label`]: case-folded, dots and spaces removed and
//! a leading `EEG` type prefix dropped, so the PhysioNet label `Fc3.`, the 10-10 name `FC3` and an
//! EDF-style `EEG FC3` all match. **Invariant:** a resolved [`Montage`] holds valid indices into the
//! channel list it was resolved against, so [`Montage::apply`] cannot fail.

use super::DspError;

/// Canonical form of a channel label for matching: lower case, without dots, spaces or a leading
/// `eeg` prefix (`"Fc3."` → `"fc3"`, `"EEG Cz"` → `"cz"`).
pub fn normalize_label(label: &str) -> String {
    let trimmed = label.trim();
    let lower = trimmed.to_lowercase();
    let rest = lower
        .strip_prefix("eeg ")
        .or_else(|| lower.strip_prefix("eeg-"))
        .unwrap_or(&lower);
    rest.chars()
        .filter(|c| *c != '.' && !c.is_whitespace())
        .collect()
}

/// One bipolar derivation `plus − minus`, by channel name.
#[derive(Debug, Clone, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Derivation {
    /// Channel added.
    pub plus: String,
    /// Channel subtracted.
    pub minus: String,
}

impl Derivation {
    /// Parses `"FC3-CP3"` (also with `−` or `–`).
    ///
    /// # Errors
    /// [`DspError::InvalidDerivation`] when the text is not two non-empty names joined by a dash.
    pub fn parse(text: &str) -> Result<Self, DspError> {
        let t = text.trim();
        let mut parts = t.split(['-', '−', '–']);
        match (parts.next(), parts.next(), parts.next()) {
            (Some(a), Some(b), None) if !a.trim().is_empty() && !b.trim().is_empty() => Ok(Self {
                plus: a.trim().to_string(),
                minus: b.trim().to_string(),
            }),
            _ => Err(DspError::InvalidDerivation(format!(
                "{text:?} is not of the form PLUS-MINUS (e.g. FC3-CP3)"
            ))),
        }
    }

    /// Parses a comma-separated list (`"FC3-CP3,FCz-CPz,FC4-CP4"`).
    ///
    /// # Errors
    /// As [`Derivation::parse`], or when the list is empty.
    pub fn parse_list(text: &str) -> Result<Vec<Self>, DspError> {
        let list: Vec<Self> = text
            .split(',')
            .filter(|s| !s.trim().is_empty())
            .map(Self::parse)
            .collect::<Result<_, _>>()?;
        if list.is_empty() {
            return Err(DspError::InvalidDerivation("no derivation given".into()));
        }
        Ok(list)
    }
}

impl std::fmt::Display for Derivation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}-{}", self.plus, self.minus)
    }
}

/// Derivations resolved to channel indices.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Montage {
    pairs: Vec<(usize, usize)>,
    n_inputs: usize,
}

impl Montage {
    /// Resolves `derivations` against the recording's channel `labels`.
    ///
    /// # Errors
    /// [`DspError::UnknownChannel`] naming the missing channel and listing the available ones;
    /// [`DspError::InvalidDerivation`] when a name matches more than one channel.
    pub fn resolve(derivations: &[Derivation], labels: &[&str]) -> Result<Self, DspError> {
        let normalized: Vec<String> = labels.iter().map(|l| normalize_label(l)).collect();
        let find = |name: &str| -> Result<usize, DspError> {
            let want = normalize_label(name);
            let hits: Vec<usize> = normalized
                .iter()
                .enumerate()
                .filter(|(_, l)| **l == want)
                .map(|(i, _)| i)
                .collect();
            match hits.as_slice() {
                [one] => Ok(*one),
                [] => Err(DspError::UnknownChannel {
                    name: name.to_string(),
                    available: labels.iter().map(|l| l.trim().to_string()).collect(),
                }),
                _ => Err(DspError::InvalidDerivation(format!(
                    "channel name {name:?} matches {} channels",
                    hits.len()
                ))),
            }
        };
        let pairs = derivations
            .iter()
            .map(|d| Ok((find(&d.plus)?, find(&d.minus)?)))
            .collect::<Result<Vec<_>, DspError>>()?;
        Ok(Self {
            pairs,
            n_inputs: labels.len(),
        })
    }

    /// Number of derivations (output channels).
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    /// Whether there are no derivations.
    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }

    /// Number of input channels the montage was resolved against.
    pub fn n_inputs(&self) -> usize {
        self.n_inputs
    }

    /// `(plus, minus)` input indices per derivation.
    pub fn pairs(&self) -> &[(usize, usize)] {
        &self.pairs
    }

    /// Writes the derivations of one input frame into `out` (missing inputs count as 0).
    pub fn apply(&self, frame: &[f64], out: &mut [f64]) {
        for (o, &(p, m)) in out.iter_mut().zip(&self.pairs) {
            let a = frame.get(p).copied().unwrap_or(0.0);
            let b = frame.get(m).copied().unwrap_or(0.0);
            *o = a - b;
        }
    }

    /// Derives whole channels: `channels[i]` is input channel i; returns one `Vec` per derivation.
    pub fn apply_channels(&self, channels: &[&[f64]]) -> Vec<Vec<f64>> {
        self.pairs
            .iter()
            .map(|&(p, m)| match (channels.get(p), channels.get(m)) {
                (Some(a), Some(b)) => a.iter().zip(b.iter()).map(|(x, y)| x - y).collect(),
                _ => Vec::new(),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn physionet_labels_match() {
        assert_eq!(normalize_label("Fc3."), "fc3");
        assert_eq!(normalize_label("Cz.."), "cz");
        assert_eq!(normalize_label(" EEG FCz "), "fcz");
        let labels = ["Fc3.", "Fcz.", "Cp3.", "Cpz."];
        let d = Derivation::parse_list("FC3-CP3,FCz-CPz").unwrap();
        let m = Montage::resolve(&d, &labels).unwrap();
        assert_eq!(m.pairs(), &[(0, 2), (1, 3)]);
        let mut out = [0.0; 2];
        m.apply(&[1.0, 2.0, 0.5, 4.0], &mut out);
        assert_eq!(out, [0.5, -2.0]);
    }

    #[test]
    fn unknown_channel_is_named() {
        let d = Derivation::parse_list("FC3-CP9").unwrap();
        let err = Montage::resolve(&d, &["Fc3.", "Cp3."]).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("CP9") && msg.contains("Cp3."), "{msg}");
    }

    #[test]
    fn bad_derivation_text() {
        assert!(Derivation::parse("FC3").is_err());
        assert!(Derivation::parse("FC3-").is_err());
        assert!(Derivation::parse("A-B-C").is_err());
        assert_eq!(Derivation::parse("FC3−CP3").unwrap().minus, "CP3");
        assert!(Derivation::parse_list(" , ").is_err());
    }
}
