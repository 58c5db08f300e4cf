//! Bearer-token authentication: Work and the mutating Control calls need
//! `authorization: Bearer <token>` when a token is configured; read-only
//! Control calls are open. The token is never logged.

use tonic::{Request, Status};

/// Compares without an early exit, so timing does not reveal a prefix.
fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Checks a request's bearer token against the configured one.
pub fn check<T>(token: Option<&str>, req: &Request<T>) -> Result<(), Status> {
    let Some(want) = token else { return Ok(()) };
    let got = req
        .metadata()
        .get("authorization")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "));
    match got {
        Some(t) if same(t.as_bytes(), want.as_bytes()) => Ok(()),
        Some(_) => Err(Status::unauthenticated("wrong bearer token")),
        None => Err(Status::unauthenticated(
            "this call needs an 'authorization: Bearer <token>' header",
        )),
    }
}
