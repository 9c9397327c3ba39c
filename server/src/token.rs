//! The operator token: from the configuration, else `SOFTBCI_TOKEN`, else generated from the
//! operating system's random source. It is compared in constant time and never logged.

use std::io::Read;

/// Environment variable that supplies the token.
pub const TOKEN_ENV: &str = "SOFTBCI_TOKEN";

/// Shortest accepted token (characters).
pub const MIN_TOKEN_CHARS: usize = 16;

/// Why no token could be obtained.
#[derive(Debug, thiserror::Error)]
pub enum TokenError {
    /// A configured token is too short or has characters that do not fit an HTTP header.
    #[error("the operator token must be at least {MIN_TOKEN_CHARS} visible ASCII characters")]
    Weak,
    /// The random source could not be read.
    #[error("cannot read /dev/urandom to generate a token: {0}")]
    Random(#[from] std::io::Error),
}

fn acceptable(t: &str) -> bool {
    t.len() >= MIN_TOKEN_CHARS && t.bytes().all(|b| b.is_ascii_graphic())
}

/// A new random token: 32 hex digits (128 bits).
///
/// # Errors
/// [`TokenError::Random`] if the OS random source is unavailable.
pub fn generate() -> Result<String, TokenError> {
    let mut bytes = [0u8; 16];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut bytes)?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

/// The token to use and whether it was generated (and must be shown to the operator).
///
/// # Errors
/// [`TokenError`] if a configured token is weak or none can be generated.
pub fn resolve(configured: Option<String>) -> Result<(String, bool), TokenError> {
    let from_env = std::env::var(TOKEN_ENV)
        .ok()
        .filter(|t| !t.trim().is_empty());
    match configured.or(from_env) {
        Some(t) => {
            let t = t.trim().to_owned();
            if acceptable(&t) {
                Ok((t, false))
            } else {
                Err(TokenError::Weak)
            }
        }
        None => Ok((generate()?, true)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generated_tokens_are_long_random_hex() {
        let a = generate().unwrap();
        let b = generate().unwrap();
        assert_eq!(a.len(), 32);
        assert!(a.bytes().all(|c| c.is_ascii_hexdigit()));
        assert_ne!(a, b);
    }

    #[test]
    fn weak_configured_tokens_are_refused() {
        assert!(matches!(
            resolve(Some("short".into())),
            Err(TokenError::Weak)
        ));
        assert!(matches!(
            resolve(Some("has a space in the middle!!".into())),
            Err(TokenError::Weak)
        ));
        let (t, generated) = resolve(Some("0123456789abcdef".into())).unwrap();
        assert_eq!(t, "0123456789abcdef");
        assert!(!generated);
    }
}
