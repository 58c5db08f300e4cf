//! Command-line output that survives a closed pipe: both binaries print through these.
//!
//! The binaries keep Rust's default of ignoring SIGPIPE, because a serving
//! master or a connected worker writes to sockets with `writev`, which raises
//! SIGPIPE when the peer has gone: with the signal's default disposition that
//! kills the process (a master died that way when a test client hung up
//! mid-message). Writing to a closed stdout then gives an `io::Error` of kind
//! `BrokenPipe`; these macros return it, and `main` ends quietly on it
//! (`master status | head`), see [`is_broken_pipe`].

/// `println!` that returns the write error instead of panicking.
#[macro_export]
macro_rules! outln {
    ($($arg:tt)*) => {{
        use ::std::io::Write as _;
        writeln!(::std::io::stdout().lock(), $($arg)*)
    }};
}

/// `print!` that returns the write error instead of panicking.
#[macro_export]
macro_rules! out {
    ($($arg:tt)*) => {{
        use ::std::io::Write as _;
        write!(::std::io::stdout().lock(), $($arg)*)
    }};
}

/// Whether an error, or any error in its source chain, is a closed pipe.
pub fn is_broken_pipe(e: &(dyn std::error::Error + 'static)) -> bool {
    let mut next = Some(e);
    while let Some(e) = next {
        if e.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
        {
            return true;
        }
        next = e.source();
    }
    false
}
