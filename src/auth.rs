//! Who may do what at the station: roles, password hashing, API tokens, session ids and CSRF
//! tokens.
//!
//! The secrets here are of two kinds, hashed differently on purpose. A person's password is
//! low-entropy, so it is stored as an argon2id PHC string (OWASP parameters: 19 MiB, 2
//! passes, 1 lane, a random 16-byte salt from the OS) and checked slowly. A machine's API
//! token and a session id are 32 random bytes: guessing is hopeless, so a SHA-256 of the
//! secret is stored and checked on every request in microseconds, compared in constant time.
//! See `docs/http.md`, "Users, roles and tokens".

use std::fmt;
use std::str::FromStr;
use std::sync::OnceLock;

use argon2::Argon2;
use argon2::password_hash::phc::PasswordHash;
use argon2::password_hash::{PasswordHasher, PasswordVerifier};
use sha2::{Digest, Sha256};

/// What a user or a token may do; ordered, each role may do what the ones below it may.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Role {
    /// Reads everything.
    Viewer,
    /// Reads, and records at the station (notes; the operator panel's actions).
    Operator,
    /// Everything, including the audit log.
    Engineer,
}

impl Role {
    /// Every role, lowest first.
    pub const ALL: [Role; 3] = [Role::Viewer, Role::Operator, Role::Engineer];

    /// The role as stored and typed: `viewer`, `operator` or `engineer`.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Viewer => "viewer",
            Role::Operator => "operator",
            Role::Engineer => "engineer",
        }
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A role name that is not `viewer`, `operator` or `engineer`.
#[derive(Debug, Clone, thiserror::Error)]
#[error("unknown role {0:?} (expected viewer, operator or engineer)")]
pub struct UnknownRole(pub String);

impl FromStr for Role {
    type Err = UnknownRole;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        Role::ALL
            .into_iter()
            .find(|role| role.as_str() == text)
            .ok_or_else(|| UnknownRole(text.to_owned()))
    }
}

/// Why a secret could not be made or checked.
#[derive(Debug, thiserror::Error)]
pub enum AuthError {
    /// The OS random number generator failed.
    #[error("cannot read random bytes from the operating system: {0}")]
    Random(getrandom::Error),
    /// argon2 refused to hash (never with a valid password and the fixed parameters).
    #[error("cannot hash the password: {0}")]
    Hash(String),
    /// A stored password hash is not a PHC string.
    #[error("stored password hash is not a valid PHC string: {0}")]
    BadHash(String),
}

/// Shortest password accepted, in characters.
pub const MIN_PASSWORD_CHARS: usize = 12;

/// Longest password accepted, in bytes (argon2 takes any length; this bounds the work a
/// login form can cause).
pub const MAX_PASSWORD_BYTES: usize = 1024;

/// Checks a new password: at least [`MIN_PASSWORD_CHARS`] characters, at most
/// [`MAX_PASSWORD_BYTES`] bytes. The message says what is wrong.
pub fn check_new_password(password: &str) -> Result<(), String> {
    let chars = password.chars().count();
    if chars == 0 {
        return Err("the password is empty".to_owned());
    }
    if chars < MIN_PASSWORD_CHARS {
        return Err(format!(
            "the password has {chars} characters; at least {MIN_PASSWORD_CHARS} are needed"
        ));
    }
    if password.len() > MAX_PASSWORD_BYTES {
        return Err(format!(
            "the password is longer than {MAX_PASSWORD_BYTES} bytes"
        ));
    }
    Ok(())
}

/// Checks a user name: 1 to 64 of `a-z 0-9 . _ -`, starting with a letter or digit (the
/// `users` table's CHECK says the same).
pub fn check_user_name(name: &str) -> Result<(), String> {
    let valid = (1..=64).contains(&name.len())
        && name
            .bytes()
            .next()
            .is_some_and(|b| b.is_ascii_lowercase() || b.is_ascii_digit())
        && name
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b"._-".contains(&b));
    if valid {
        Ok(())
    } else {
        Err(format!(
            "invalid user name {name:?}: 1 to 64 characters of a-z, 0-9, '.', '_', '-', \
             starting with a letter or digit"
        ))
    }
}

/// The argon2id hash of `password` as a PHC string, with a fresh random salt. CPU-heavy
/// (tens of milliseconds): in async code run it in `spawn_blocking`.
pub fn hash_password(password: &str) -> Result<String, AuthError> {
    let hash: PasswordHash = Argon2::default()
        .hash_password(password.as_bytes())
        .map_err(|e| AuthError::Hash(e.to_string()))?;
    Ok(hash.to_string())
}

/// Does `password` match the PHC string `phc`? CPU-heavy like [`hash_password`].
pub fn verify_password(password: &str, phc: &str) -> Result<bool, AuthError> {
    let hash = PasswordHash::new(phc).map_err(|e| AuthError::BadHash(e.to_string()))?;
    Ok(Argon2::default()
        .verify_password(password.as_bytes(), &hash)
        .is_ok())
}

/// Checks `password` against the hash of a user that does not exist, taking as long as
/// [`verify_password`] does for one that does, and answers `false`: a login for an unknown
/// name cannot be told apart by its time.
pub fn verify_against_dummy(password: &str) -> bool {
    static DUMMY: OnceLock<Option<String>> = OnceLock::new();
    let dummy = DUMMY.get_or_init(|| hash_password("not the password of anybody").ok());
    if let Some(phc) = dummy {
        let _ = verify_password(password, phc);
    }
    false
}

/// Computes the dummy hash of [`verify_against_dummy`] now, so that the first login for an
/// unknown name does not take longer than later ones (call it on the blocking pool when a
/// server starts).
pub fn warm_up() {
    let _ = verify_against_dummy("");
}

/// `n` random bytes from the operating system.
fn random_bytes<const N: usize>() -> Result<[u8; N], AuthError> {
    let mut bytes = [0u8; N];
    getrandom::fill(&mut bytes).map_err(AuthError::Random)?;
    Ok(bytes)
}

/// Lower-case hex of `bytes`.
fn hex(bytes: &[u8]) -> String {
    use std::fmt::Write as _;
    bytes.iter().fold(String::new(), |mut text, b| {
        let _ = write!(text, "{b:02x}");
        text
    })
}

/// SHA-256 of `bytes`.
pub fn sha256(bytes: &[u8]) -> [u8; 32] {
    Sha256::digest(bytes).into()
}

/// `a == b` in time that depends only on the lengths.
pub fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// The prefix of every API token.
pub const TOKEN_PREFIX: &str = "sct_";

/// A new API token's secret part: 64 hex characters (32 random bytes). The token shown to
/// its owner is [`format_token`] of it and the row id; only [`sha256`] of the secret text is
/// stored.
pub fn new_token_secret() -> Result<String, AuthError> {
    Ok(hex(&random_bytes::<32>()?))
}

/// The token as shown once: `sct_<id>_<secret>`.
pub fn format_token(id: i64, secret: &str) -> String {
    format!("{TOKEN_PREFIX}{id}_{secret}")
}

/// Splits a token into its row id and secret part; `None` if it is not shaped like one.
pub fn parse_token(token: &str) -> Option<(i64, &str)> {
    let rest = token.strip_prefix(TOKEN_PREFIX)?;
    let (id, secret) = rest.split_once('_')?;
    let id = id.parse::<i64>().ok().filter(|id| *id > 0)?;
    (secret.len() == 64 && secret.bytes().all(|b| b.is_ascii_hexdigit())).then_some((id, secret))
}

/// A new session id for the cookie: 64 hex characters (32 random bytes). Only [`sha256`] of
/// it is stored.
pub fn new_session_id() -> Result<String, AuthError> {
    Ok(hex(&random_bytes::<32>()?))
}

/// A new CSRF token: 64 hex characters (32 random bytes).
pub fn new_csrf_token() -> Result<String, AuthError> {
    Ok(hex(&random_bytes::<32>()?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn password_hash_is_argon2id_and_verifies_only_the_right_password() {
        let phc = hash_password("correct horse battery").unwrap();
        assert!(phc.starts_with("$argon2id$v=19$"), "{phc}");
        assert!(phc.contains("m=19456,t=2,p=1"), "OWASP parameters: {phc}");
        assert!(verify_password("correct horse battery", &phc).unwrap());
        assert!(!verify_password("correct horse batterx", &phc).unwrap());
        assert!(!verify_password("", &phc).unwrap());
    }

    #[test]
    fn the_same_password_hashes_differently_each_time() {
        let a = hash_password("correct horse battery").unwrap();
        let b = hash_password("correct horse battery").unwrap();
        assert_ne!(a, b, "a fresh salt per hash");
    }

    #[test]
    fn a_malformed_stored_hash_is_an_error_not_a_match() {
        assert!(verify_password("x", "plaintext").is_err());
        assert!(!verify_against_dummy("anything"));
    }

    #[test]
    fn roles_are_ordered_and_round_trip() {
        assert!(Role::Engineer > Role::Operator && Role::Operator > Role::Viewer);
        for role in Role::ALL {
            assert_eq!(role.as_str().parse::<Role>().unwrap(), role);
        }
        assert!("admin".parse::<Role>().is_err());
    }

    #[test]
    fn tokens_parse_back_and_malformed_ones_do_not() {
        let secret = new_token_secret().unwrap();
        let token = format_token(42, &secret);
        assert_eq!(parse_token(&token), Some((42, secret.as_str())));
        assert_eq!(parse_token("sct_42_short"), None);
        assert_eq!(parse_token(&format!("sct_0_{secret}")), None);
        assert_eq!(parse_token(&format!("xyz_42_{secret}")), None);
        assert_ne!(new_token_secret().unwrap(), secret);
    }

    #[test]
    fn password_and_name_rules() {
        assert!(check_new_password("").is_err());
        assert!(check_new_password("elevenchars").is_err());
        assert!(check_new_password("twelve chars").is_ok());
        assert!(check_user_name("alice").is_ok());
        assert!(check_user_name("a.b-c_9").is_ok());
        assert!(check_user_name("Alice").is_err());
        assert!(check_user_name("-alice").is_err());
        assert!(check_user_name("").is_err());
        assert!(check_user_name("al ice").is_err());
    }

    #[test]
    fn constant_time_eq_compares() {
        assert!(constant_time_eq(b"abc", b"abc"));
        assert!(!constant_time_eq(b"abc", b"abd"));
        assert!(!constant_time_eq(b"abc", b"ab"));
    }
}
