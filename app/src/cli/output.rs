//! Output conventions shared by every subcommand: JSON or human text, exit codes.

use serde::Serialize;

/// Why a command failed, which decides its exit code.
#[derive(Debug)]
pub enum Failure {
    /// Bad input or arguments (exit code 2).
    BadInput(anyhow::Error),
    /// Anything else (exit code 1).
    Other(anyhow::Error),
}

impl Failure {
    /// The error to print.
    pub fn error(&self) -> &anyhow::Error {
        match self {
            Failure::BadInput(e) | Failure::Other(e) => e,
        }
    }

    /// The message to print: the error and its causes, each cause once. Errors that put their
    /// source into their own text (`"{path}: {source}"`) are not followed by it a second time.
    pub fn message(&self) -> String {
        error_message(self.error())
    }

    /// The process exit code.
    pub fn exit_code(&self) -> u8 {
        match self {
            Failure::BadInput(_) => 2,
            Failure::Other(_) => 1,
        }
    }
}

/// An error and its causes as one line, leaving out each cause whose text the line already ends
/// with (so `"x.mcap: File exists (os error 17)"` is not printed with its cause again).
pub fn error_message(error: &anyhow::Error) -> String {
    let mut line = error.to_string();
    for cause in error.chain().skip(1) {
        let text = cause.to_string();
        if !line.ends_with(&text) {
            line.push_str(": ");
            line.push_str(&text);
        }
    }
    line
}

/// Shorthand for a bad-input failure.
pub fn bad_input(error: impl Into<anyhow::Error>) -> Failure {
    Failure::BadInput(error.into())
}

/// Shorthand for another failure.
pub fn other(error: impl Into<anyhow::Error>) -> Failure {
    Failure::Other(error.into())
}

/// Prints `value` as pretty JSON on stdout.
pub fn print_json(value: &impl Serialize) -> Result<(), Failure> {
    let text = serde_json::to_string_pretty(value).map_err(other)?;
    println!("{text}");
    Ok(())
}

/// The failure of an output check: files that would be overwritten are the user's argument
/// (exit code 2) and the message says how to allow it; other I/O errors exit with 1.
pub fn output_failure(error: p2pt_engine::outputs::OutputError) -> Failure {
    match error {
        e @ p2pt_engine::outputs::OutputError::WouldOverwrite { .. } => bad_input(anyhow::anyhow!(
            "{e}; pass --overwrite to replace them, or write to another folder with -o"
        )),
        e => other(e),
    }
}

/// Formats numbers with a fixed precision, space separated.
pub fn fmt_numbers(values: &[f64], precision: usize) -> String {
    values
        .iter()
        .map(|v| format!("{v:.precision$}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Parses numbers given as separate arguments or comma/space separated inside them.
pub fn parse_numbers(args: &[String], what: &str) -> Result<Vec<f64>, Failure> {
    let mut out = Vec::new();
    for arg in args {
        for token in arg
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|t| !t.is_empty())
        {
            let value: f64 = token
                .parse()
                .map_err(|_| bad_input(anyhow::anyhow!("{what}: '{token}' is not a number")))?;
            out.push(value);
        }
    }
    Ok(out)
}

/// The first executable `name` on PATH.
pub fn find_on_path(name: &str) -> Option<std::path::PathBuf> {
    std::env::var_os("PATH")
        .iter()
        .flat_map(std::env::split_paths)
        .map(|dir| dir.join(name))
        .find(|p| p.is_file())
}

/// Parses `WIDTHxHEIGHT` (pixels), each side within `range`; the message names the text.
pub fn parse_size(text: &str, range: std::ops::RangeInclusive<u32>) -> Result<[u32; 2], String> {
    let (w, h) = text
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("size '{text}' is not WIDTHxHEIGHT (e.g. 1280x720)"))?;
    let parse = |s: &str| {
        s.trim()
            .parse::<u32>()
            .ok()
            .filter(|v| range.contains(v))
            .ok_or_else(|| {
                format!(
                    "size '{text}': '{s}' is not a number of pixels in {}..={}",
                    range.start(),
                    range.end()
                )
            })
    };
    Ok([parse(w)?, parse(h)?])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cause_already_in_the_message_is_not_repeated() {
        let io = std::io::Error::new(std::io::ErrorKind::AlreadyExists, "File exists (os error 17)");
        let error = p2pt_engine::outputs::OutputError::Io {
            path: "x.mcap".into(),
            source: io,
        };
        assert_eq!(
            error_message(&anyhow::Error::new(error)),
            "x.mcap: File exists (os error 17)"
        );
        let chained = anyhow::anyhow!("inner").context("outer");
        assert_eq!(error_message(&chained), "outer: inner");
    }
}
