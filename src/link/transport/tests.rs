//! Unit tests of the link's pure parts: key parsing, the rate limit, the error
//! sorting and the connection-string schemes.

use std::io;

use super::connect::kind_of;
use super::*;

#[test]
fn key_parses_hex_and_raw_and_rejects_the_rest() {
    let hex = "00112233445566778899aabbccddeeff00112233445566778899AABBCCDDEEFF\n";
    let k = SigningKey::parse(hex.as_bytes()).unwrap();
    assert_eq!(k.0[0..3], [0x00, 0x11, 0x22]);
    assert_eq!(k.0[31], 0xFF);
    let raw = [7u8; 32];
    assert_eq!(SigningKey::parse(&raw), Some(SigningKey::from_secret(raw)));
    assert!(SigningKey::parse(b"abc").is_none());
    assert!(SigningKey::parse(&hex.replace('a', "g").into_bytes()).is_none());
    // A 32-character passphrase is text, never raw key bytes.
    let e = SigningKey::parse_content(b"correct horse battery staple 123").unwrap_err();
    assert!(
        e.contains("32 characters of text") && e.contains("sha256sum"),
        "{e}"
    );
    let e = SigningKey::parse_content(&hex.as_bytes()[..63]).unwrap_err();
    assert!(e.starts_with("63 hexadecimal characters"), "{e}");
    let e = SigningKey::parse_content(&[0u8, 1, 2]).unwrap_err();
    assert!(e.starts_with("3 bytes of binary data"), "{e}");
    assert_eq!(format!("{k:?}"), "SigningKey(<redacted>)");
}

#[test]
fn rate_limit_admits_one_per_interval_and_counts_the_rest() {
    let mut r = RateLimit::new(1_000);
    assert_eq!(r.admit(0), Some(0));
    assert_eq!(r.admit(10), None);
    assert_eq!(r.admit(999), None);
    assert_eq!(r.admit(1_000), Some(2));
    assert_eq!(r.admit(5_000), Some(0));
}

#[test]
fn errors_are_sorted() {
    let timeout = LinkError::RecvTimeout { timeout_ms: 1 };
    assert_eq!(timeout.class(), ErrorClass::Silent);
    assert_eq!(LinkError::NothingSent.class(), ErrorClass::Transient);
    let eof = |kind| LinkError::Recv {
        kind,
        source: io::ErrorKind::UnexpectedEof.into(),
    };
    assert_eq!(eof(TransportKind::Tcp).class(), ErrorClass::Fatal);
    assert_eq!(eof(TransportKind::Serial).class(), ErrorClass::Fatal);
    assert_eq!(eof(TransportKind::Udp).class(), ErrorClass::Transient);
    let refused = LinkError::Send {
        kind: TransportKind::Udp,
        source: io::ErrorKind::ConnectionRefused.into(),
    };
    assert_eq!(refused.class(), ErrorClass::Transient);
    assert_eq!(
        kind_of("serial:/dev/ttyAMA0:921600"),
        Some(TransportKind::Serial)
    );
    assert_eq!(kind_of("bogus:1"), None);
}
