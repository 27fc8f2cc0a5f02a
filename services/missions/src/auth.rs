//! Operator API keys and robot credentials: generation, argon2id hashing at rest,
//! verification with a short-lived in-memory cache (argon2 is deliberately slow),
//! scopes, and a token bucket per key.

use crate::MissionsError;
use crate::store::MissionStore;
use std::collections::HashMap;
use std::sync::Mutex;
use std::time::{Duration, Instant};
use uuid::Uuid;

/// What a key may do.
pub mod scope {
    pub const READ: &str = "missions:read";
    pub const WRITE: &str = "missions:write";
    pub const ROBOTS: &str = "robots:write";
    pub const KEYS: &str = "keys:admin";
    pub const ALL: [&str; 4] = [READ, WRITE, ROBOTS, KEYS];
}

/// argon2id parameters: 19 MiB, 2 passes, 1 lane (the OWASP minimum for argon2id).
const M_COST_KIB: u32 = 19 * 1024;
const T_COST: u32 = 2;
const P_COST: u32 = 1;
const HASH_BYTES: usize = 32;

fn argon() -> Result<argon2::Argon2<'static>, MissionsError> {
    let params = argon2::Params::new(M_COST_KIB, T_COST, P_COST, Some(HASH_BYTES))
        .map_err(|e| MissionsError::Internal(format!("argon2 params: {e}")))?;
    Ok(argon2::Argon2::new(
        argon2::Algorithm::Argon2id,
        argon2::Version::V0x13,
        params,
    ))
}

/// `argon2id$m=<kib>,t=<passes>,p=<lanes>$<salt hex>$<hash hex>`.
pub fn hash_secret(secret: &str) -> Result<String, MissionsError> {
    let salt = *Uuid::new_v4().as_bytes();
    let mut out = [0u8; HASH_BYTES];
    argon()?
        .hash_password_into(secret.as_bytes(), &salt, &mut out)
        .map_err(|e| MissionsError::Internal(format!("argon2: {e}")))?;
    Ok(format!(
        "argon2id$m={M_COST_KIB},t={T_COST},p={P_COST}${}${}",
        hex(&salt),
        hex(&out)
    ))
}

/// Whether `secret` matches `stored` (constant time in the hash comparison).
pub fn verify_secret(secret: &str, stored: &str) -> bool {
    let parts: Vec<&str> = stored.split('$').collect();
    let [alg, params, salt, hash] = parts[..] else {
        return false;
    };
    if alg != "argon2id" {
        return false;
    }
    let mut m = None;
    let mut t = None;
    let mut p = None;
    for kv in params.split(',') {
        match kv.split_once('=') {
            Some(("m", v)) => m = v.parse::<u32>().ok(),
            Some(("t", v)) => t = v.parse::<u32>().ok(),
            Some(("p", v)) => p = v.parse::<u32>().ok(),
            _ => return false,
        }
    }
    let (Some(m), Some(t), Some(p), Some(salt), Some(hash)) = (m, t, p, unhex(salt), unhex(hash))
    else {
        return false;
    };
    let Ok(params) = argon2::Params::new(m, t, p, Some(hash.len())) else {
        return false;
    };
    let a = argon2::Argon2::new(argon2::Algorithm::Argon2id, argon2::Version::V0x13, params);
    let mut out = vec![0u8; hash.len()];
    if a.hash_password_into(secret.as_bytes(), &salt, &mut out)
        .is_err()
    {
        return false;
    }
    out.iter().zip(&hash).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn unhex(s: &str) -> Option<Vec<u8>> {
    if !s.len().is_multiple_of(2) {
        return None;
    }
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(s.get(i..i + 2)?, 16).ok())
        .collect()
}

fn random_token(n_uuids: usize) -> String {
    (0..n_uuids)
        .map(|_| Uuid::new_v4().simple().to_string())
        .collect()
}

/// A new operator key: `(key_id, full key to show once)`.
pub fn new_key() -> (String, String) {
    let id = random_token(1)[..12].to_string();
    let secret = random_token(2);
    (id.clone(), format!("navi_{id}_{secret}"))
}

/// A new robot credential, shown once.
pub fn new_robot_credential() -> String {
    format!("navirobot_{}", random_token(2))
}

/// Splits `navi_<id>_<secret>`.
pub fn parse_key(key: &str) -> Option<(&str, &str)> {
    let rest = key.strip_prefix("navi_")?;
    let (id, secret) = rest.split_once('_')?;
    let ok = |s: &str, n: std::ops::RangeInclusive<usize>| {
        n.contains(&s.len()) && s.bytes().all(|b| b.is_ascii_alphanumeric())
    };
    (ok(id, 8..=32) && ok(secret, 16..=128)).then_some((id, secret))
}

/// Who is calling.
#[derive(Debug, Clone)]
pub struct Principal {
    pub tenant: Uuid,
    pub key_id: String,
    pub scopes: Vec<String>,
}

impl Principal {
    pub fn require(&self, scope: &str) -> Result<(), MissionsError> {
        if self.scopes.iter().any(|s| s == scope) {
            Ok(())
        } else {
            Err(MissionsError::Forbidden(format!(
                "the key lacks scope {scope}"
            )))
        }
    }
}

struct Bucket {
    tokens: f64,
    at: Instant,
}

/// Key verification with a cache of recent successes, and per-key rate limits.
pub struct Authenticator {
    store: MissionStore,
    cache_ttl: Duration,
    rate_per_s: f64,
    burst: f64,
    verified: Mutex<HashMap<String, (String, Principal, Instant)>>,
    buckets: Mutex<HashMap<String, Bucket>>,
}

/// Bound on cached keys and buckets (oldest-agnostic: the map is cleared when full).
const CACHE_ENTRIES: usize = 10_000;

impl Authenticator {
    pub fn new(store: MissionStore, rate_per_s: f64, burst: u32) -> Self {
        Authenticator {
            store,
            cache_ttl: Duration::from_secs(30),
            rate_per_s,
            burst: f64::from(burst.max(1)),
            verified: Mutex::new(HashMap::new()),
            buckets: Mutex::new(HashMap::new()),
        }
    }

    /// The principal of an `Authorization` header value, rate limited.
    pub async fn authenticate(&self, header: Option<&str>) -> Result<Principal, MissionsError> {
        let unauth = || {
            MissionsError::Unauthenticated(
                "a valid `Authorization: Bearer navi_...` key is required".into(),
            )
        };
        // The scheme is case-insensitive (RFC 7235 section 2.1): `bearer` is `Bearer`.
        let key = header
            .and_then(|h| h.trim_start().split_once(' '))
            .filter(|(scheme, _)| scheme.eq_ignore_ascii_case("bearer"))
            .map(|(_, key)| key.trim())
            .ok_or_else(unauth)?;
        let (id, secret) = parse_key(key).ok_or_else(unauth)?;
        let cached = {
            let m = self
                .verified
                .lock()
                .map_err(|_| MissionsError::Internal("auth cache".into()))?;
            m.get(id)
                .filter(|(s, _, at)| s == secret && at.elapsed() < self.cache_ttl)
                .map(|(_, p, _)| p.clone())
        };
        let principal = match cached {
            Some(p) => p,
            None => {
                let row = self.store.key(id).await?.ok_or_else(unauth)?;
                if row.revoked {
                    return Err(unauth());
                }
                let hash = row.secret_hash.clone();
                let s = secret.to_string();
                let ok = tokio::task::spawn_blocking(move || verify_secret(&s, &hash))
                    .await
                    .map_err(|e| MissionsError::Internal(e.to_string()))?;
                if !ok {
                    return Err(unauth());
                }
                let p = Principal {
                    tenant: row.tenant_id,
                    key_id: row.key_id,
                    scopes: row.scopes,
                };
                let mut m = self
                    .verified
                    .lock()
                    .map_err(|_| MissionsError::Internal("auth cache".into()))?;
                if m.len() >= CACHE_ENTRIES {
                    m.clear();
                }
                m.insert(
                    id.to_string(),
                    (secret.to_string(), p.clone(), Instant::now()),
                );
                p
            }
        };
        self.take_token(&principal.key_id)?;
        Ok(principal)
    }

    /// Forgets a key at once (revocation must not wait for the cache to expire).
    pub fn forget(&self, key_id: &str) {
        if let Ok(mut m) = self.verified.lock() {
            m.remove(key_id);
        }
    }

    fn take_token(&self, key_id: &str) -> Result<(), MissionsError> {
        let mut m = self
            .buckets
            .lock()
            .map_err(|_| MissionsError::Internal("rate limiter".into()))?;
        if m.len() >= CACHE_ENTRIES && !m.contains_key(key_id) {
            m.clear();
        }
        let now = Instant::now();
        let b = m.entry(key_id.to_string()).or_insert(Bucket {
            tokens: self.burst,
            at: now,
        });
        b.tokens =
            (b.tokens + now.duration_since(b.at).as_secs_f64() * self.rate_per_s).min(self.burst);
        b.at = now;
        if b.tokens < 1.0 {
            return Err(MissionsError::RateLimited(format!(
                "rate limit of {} requests/s exceeded for key {key_id}",
                self.rate_per_s
            )));
        }
        b.tokens -= 1.0;
        Ok(())
    }
}

/// Creates a tenant and its first key with every scope; returns (tenant, full key).
pub async fn bootstrap_tenant(
    store: &MissionStore,
    name: &str,
) -> Result<(Uuid, String), MissionsError> {
    let tenant = store.create_tenant(name).await?;
    let key = create_key(store, tenant, &scope::ALL.map(String::from), "bootstrap").await?;
    Ok((tenant, key))
}

/// A new key of `tenant` with `scopes`; the full key is returned once, only its hash kept.
pub async fn create_key(
    store: &MissionStore,
    tenant: Uuid,
    scopes: &[String],
    label: &str,
) -> Result<String, MissionsError> {
    for s in scopes {
        if !scope::ALL.contains(&s.as_str()) {
            return Err(MissionsError::Invalid(format!(
                "scopes: unknown scope {}",
                navi_service::echo(s)
            )));
        }
    }
    if scopes.is_empty() {
        return Err(MissionsError::Invalid(
            "a key needs at least one scope".into(),
        ));
    }
    if label.chars().count() > 256 {
        return Err(MissionsError::Invalid(
            "label must be at most 256 characters".into(),
        ));
    }
    let (id, key) = new_key();
    let secret = parse_key(&key)
        .map(|(_, s)| s.to_string())
        .ok_or_else(|| MissionsError::Internal("generated key does not parse".into()))?;
    let hash = tokio::task::spawn_blocking(move || hash_secret(&secret))
        .await
        .map_err(|e| MissionsError::Internal(e.to_string()))??;
    store.insert_key(tenant, &id, &hash, scopes, label).await?;
    Ok(key)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn secrets_verify_only_against_their_own_hash() {
        let h = hash_secret("correct horse").expect("hash");
        assert!(h.starts_with("argon2id$"));
        assert!(!h.contains("correct"));
        assert!(verify_secret("correct horse", &h));
        assert!(!verify_secret("correct horsE", &h));
        assert!(!verify_secret(
            "correct horse",
            "argon2id$m=8,t=1,p=1$zz$00"
        ));
        assert!(!verify_secret("correct horse", "plain"));
        assert_ne!(hash_secret("correct horse").expect("hash"), h, "salted");
    }

    #[test]
    fn keys_parse_and_malformed_keys_do_not() {
        let (id, key) = new_key();
        assert_eq!(parse_key(&key).map(|(i, _)| i.to_string()), Some(id));
        for bad in [
            "",
            "navi_",
            "navi_abc_def",
            "xnavi_abcdefgh_0123456789abcdef0",
            "navi_abcdefgh_01234567-9abcdef0",
        ] {
            assert!(parse_key(bad).is_none(), "{bad}");
        }
    }
}
