//! Robot ids (and dates) from recording paths: `--robot-id-from '{robot}/{date}/*.mcap'`.
//!
//! A pattern is matched against the last components of a path, one pattern component per
//! path component (so `{robot}/{date}.mcap` matches `fleet/r3/2026-11-02.mcap`). Within a
//! component, `{robot}` and `{date}` capture text (any characters but `/`), `*` matches any
//! text, everything else is literal. `{date}` must be a `YYYY-MM-DD` date.

use std::path::Path;

#[derive(Clone, Debug, PartialEq)]
enum Token {
    Literal(String),
    Star,
    Robot,
    Date,
}

/// A parsed `--robot-id-from` pattern.
#[derive(Clone, Debug, PartialEq)]
pub struct Pattern {
    text: String,
    components: Vec<Vec<Token>>,
}

/// What a pattern found in a path.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Captures {
    pub robot: Option<String>,
    /// `YYYY-MM-DD`.
    pub date: Option<String>,
}

impl Pattern {
    /// Parses a pattern; it must contain `{robot}` exactly once, `{date}` at most once.
    pub fn parse(text: &str) -> Result<Pattern, String> {
        let help = "e.g. '{robot}/{date}/*.mcap' or '{robot}_{date}.mcap'";
        let mut components = Vec::new();
        for comp in text.trim_start_matches("./").split('/') {
            if comp.is_empty() {
                return Err(format!(
                    "robot id pattern '{text}' has an empty component ({help})"
                ));
            }
            let mut tokens = Vec::new();
            let mut rest = comp;
            while !rest.is_empty() {
                if let Some(r) = rest.strip_prefix("{robot}") {
                    tokens.push(Token::Robot);
                    rest = r;
                } else if let Some(r) = rest.strip_prefix("{date}") {
                    tokens.push(Token::Date);
                    rest = r;
                } else if let Some(r) = rest.strip_prefix('*') {
                    tokens.push(Token::Star);
                    rest = r;
                } else if rest.starts_with('{') {
                    return Err(format!(
                        "robot id pattern '{text}': unknown placeholder in '{rest}' (only {{robot}} and {{date}}; {help})"
                    ));
                } else {
                    let end = rest.find(['{', '*']).unwrap_or(rest.len());
                    tokens.push(Token::Literal(rest[..end].to_string()));
                    rest = &rest[end..];
                }
            }
            components.push(tokens);
        }
        let count = |t: &Token| components.iter().flatten().filter(|x| *x == t).count();
        if count(&Token::Robot) != 1 {
            return Err(format!(
                "robot id pattern '{text}' must contain {{robot}} exactly once ({help})"
            ));
        }
        if count(&Token::Date) > 1 {
            return Err(format!(
                "robot id pattern '{text}' contains {{date}} more than once ({help})"
            ));
        }
        Ok(Pattern {
            text: text.to_string(),
            components,
        })
    }

    pub fn as_str(&self) -> &str {
        &self.text
    }

    /// Matches the path's last components; None when it does not match (or `{date}` is not
    /// a date).
    pub fn captures(&self, path: &str) -> Option<Captures> {
        let parts: Vec<&str> = path.split(['/', '\\']).filter(|p| !p.is_empty()).collect();
        let n = self.components.len();
        if parts.len() < n {
            return None;
        }
        let mut out = Captures::default();
        for (tokens, part) in self.components.iter().zip(&parts[parts.len() - n..]) {
            if !match_component(tokens, part, &mut out) {
                return None;
            }
        }
        if let Some(d) = &out.date {
            super::time::parse_date(d)?;
        }
        Some(out)
    }

    /// [`Pattern::captures`] of a path, or an error saying what did not match.
    pub fn captures_path(&self, path: &Path) -> Result<Captures, String> {
        let s = path.to_string_lossy();
        self.captures(&s).ok_or_else(|| {
            format!(
                "{s} does not match --robot-id-from '{}' (the pattern is matched against the path's last {} component(s); {{date}} must be YYYY-MM-DD); give --robot-id, or a pattern that fits the layout",
                self.text,
                self.components.len()
            )
        })
    }
}

/// Backtracking match of one component; captures are written on success.
fn match_component(tokens: &[Token], text: &str, out: &mut Captures) -> bool {
    fn go(tokens: &[Token], text: &str, caps: &mut Vec<(Token, String)>) -> bool {
        let Some((first, rest)) = tokens.split_first() else {
            return text.is_empty();
        };
        match first {
            Token::Literal(l) => text
                .strip_prefix(l.as_str())
                .is_some_and(|t| go(rest, t, caps)),
            Token::Star | Token::Robot | Token::Date => {
                let min = usize::from(*first != Token::Star);
                for cut in (min..=text.len()).filter(|&i| text.is_char_boundary(i)) {
                    caps.push((first.clone(), text[..cut].to_string()));
                    if go(rest, &text[cut..], caps) {
                        return true;
                    }
                    caps.pop();
                }
                false
            }
        }
    }
    let mut caps = Vec::new();
    if !go(tokens, text, &mut caps) {
        return false;
    }
    for (t, v) in caps {
        match t {
            Token::Robot => out.robot = Some(v),
            Token::Date => out.date = Some(v),
            _ => {}
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(pattern: &str, path: &str, robot: Option<&str>, date: Option<&str>) {
        let p = Pattern::parse(pattern).unwrap();
        let c = p.captures(path);
        assert_eq!(
            c.as_ref().map(|c| (c.robot.as_deref(), c.date.as_deref())),
            robot.map(|r| (Some(r), date)),
            "{pattern} on {path}"
        );
    }

    #[test]
    fn patterns_capture_robot_and_date_from_the_last_components() {
        check(
            "{robot}/{date}/*.mcap",
            "/data/r07/2026-11-02/a.mcap",
            Some("r07"),
            Some("2026-11-02"),
        );
        check(
            "{robot}/{date}.mcap",
            "fleet/r1/2026-11-02.mcap",
            Some("r1"),
            Some("2026-11-02"),
        );
        check(
            "{robot}_{date}.mcap",
            "x/r1_2026-11-02.mcap",
            Some("r1"),
            Some("2026-11-02"),
        );
        check("{robot}/*.mcap", "r1/2026-11-02.mcap", Some("r1"), None);
        check("{robot}/{date}.mcap", "r1/yesterday.mcap", None, None);
        check("{robot}/{date}.mcap", "2026-11-02.mcap", None, None);
        check("{robot}/{date}.mcap", "r1/2026-11-02.bag", None, None);
    }

    #[test]
    fn bad_patterns_say_what_is_wrong() {
        for (p, msg) in [
            ("{date}/*.mcap", "exactly once"),
            ("{robot}/{day}.mcap", "unknown placeholder"),
            ("{robot}//x", "empty component"),
            ("{robot}/{date}/{date}", "more than once"),
        ] {
            let e = Pattern::parse(p).unwrap_err();
            assert!(e.contains(msg), "{p}: {e}");
        }
    }
}
