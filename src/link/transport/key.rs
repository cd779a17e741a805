//! The MAVLink 2 signing secret and its key file (the rules are in the module docs of
//! [`super`], "Signing key files"): 64 hex characters or 32 raw bytes, refused when
//! group or others may read it or when it looks like a passphrase.

use std::fmt;
use std::io;
use std::path::Path;

use mavlink::SigningConfig;
use thiserror::Error;

/// Errors loading a signing key (each one line naming the file).
#[derive(Debug, Error)]
pub enum KeyError {
    /// The file cannot be read.
    #[error("signing key {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        #[source]
        source: io::Error,
    },
    /// The file is readable by its group or by others: the secret is not secret.
    #[error(
        "signing key {path}: mode {mode:04o} lets group or others read the secret; refused: run `chmod 600 {path}`"
    )]
    Permissions {
        /// The file.
        path: String,
        /// Its permission bits.
        mode: u32,
    },
    /// The content is neither 64 hex characters nor 32 raw bytes, or looks like a
    /// passphrase.
    #[error("signing key {path}: {found}")]
    Format {
        /// The file.
        path: String,
        /// What the file holds instead, and what to do.
        found: String,
    },
}

/// A MAVLink 2 signing secret (32 bytes). Its `Debug` never shows the secret.
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey(pub(super) [u8; 32]);

impl fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("SigningKey(<redacted>)")
    }
}

/// Printable ASCII (what a typed passphrase is made of).
fn is_text(bytes: &[u8]) -> bool {
    !bytes.is_empty() && bytes.iter().all(|b| (0x20..=0x7E).contains(b))
}

impl SigningKey {
    /// A key from its 32 secret bytes.
    #[must_use]
    pub fn from_secret(secret: [u8; 32]) -> Self {
        Self(secret)
    }

    /// Parse key file content (the rules are in the module doc): exactly 64 hex
    /// characters, optionally followed by a newline (trailing whitespace), or exactly
    /// 32 raw bytes that are not all printable text.
    ///
    /// # Errors
    /// A sentence saying what the content is instead (its length, hex or not, text
    /// that looks like a passphrase), for [`KeyError::Format`].
    pub fn parse_content(content: &[u8]) -> Result<Self, String> {
        let text = content.trim_ascii_end();
        if text.len() == 64 && text.iter().all(u8::is_ascii_hexdigit) {
            let mut key = [0u8; 32];
            for (out, pair) in key.iter_mut().zip(text.chunks_exact(2)) {
                let digit = |c: u8| char::from(c).to_digit(16).unwrap_or(0);
                *out = u8::try_from(digit(pair[0]) * 16 + digit(pair[1])).unwrap_or(0);
            }
            return Ok(Self(key));
        }
        if is_text(text) {
            let n = text.len();
            if text.iter().all(u8::is_ascii_hexdigit) {
                return Err(format!(
                    "{n} hexadecimal characters, expected exactly 64 (32 bytes)"
                ));
            }
            return Err(format!(
                "{n} characters of text, not 64 hexadecimal characters: this looks like a passphrase, which is never used as key bytes; store its SHA-256 as 64 hex characters (MAVProxy's key for `signing setup PASSPHRASE`): printf '%s' 'PASSPHRASE' | sha256sum | cut -d' ' -f1 > KEYFILE && chmod 600 KEYFILE"
            ));
        }
        if let Ok(raw) = <[u8; 32]>::try_from(content) {
            return Ok(Self(raw));
        }
        Err(format!(
            "{} bytes of binary data (not text), expected 64 hexadecimal characters or exactly 32 raw bytes",
            content.len()
        ))
    }

    /// [`SigningKey::parse_content`], without the reason.
    #[must_use]
    pub fn parse(content: &[u8]) -> Option<Self> {
        Self::parse_content(content).ok()
    }

    /// Load a key file (see the module doc for the rules): refused when group or
    /// others may read it (Unix), or when its content is not a key.
    ///
    /// # Errors
    /// [`KeyError::Io`] when unreadable, [`KeyError::Permissions`] when group/world
    /// readable, [`KeyError::Format`] when malformed; all name the path.
    pub fn load(path: &Path) -> Result<Self, KeyError> {
        let shown = path.display().to_string();
        let io = |source| KeyError::Io {
            path: shown.clone(),
            source,
        };
        let file = std::fs::File::open(path).map_err(io)?;
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt as _;
            let mode = file.metadata().map_err(io)?.permissions().mode() & 0o7777;
            if mode & 0o077 != 0 {
                return Err(KeyError::Permissions {
                    path: shown.clone(),
                    mode,
                });
            }
        }
        let mut content = Vec::with_capacity(80);
        // Anything longer than a hex key with a newline is not a key: read a little
        // more than that, never a whole large file.
        io::Read::read_to_end(&mut io::Read::take(file, 4096), &mut content).map_err(io)?;
        Self::parse_content(&content).map_err(|found| KeyError::Format {
            path: shown.clone(),
            found: found.replace("KEYFILE", &shown),
        })
    }

    pub(super) fn config(&self, link_id: u8) -> SigningConfig {
        // Sign what we send; accept only correctly signed MAVLink 2 frames.
        SigningConfig::new(self.0, link_id, true, false)
    }
}
