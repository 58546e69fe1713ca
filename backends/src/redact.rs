//! Keeping keys out of what is shown and stored (error texts, notes, checkpoints): servers and
//! proxies echo request headers into error bodies, and a plugin may quote its own key.

/// What a redacted key reads as.
pub const MARK: &str = "[redacted]";

/// Keys shorter than this are not searched for as such (replacing every "ab" would garble the
/// text); the key-like patterns still apply to them.
const MIN_KEY_CHARS: usize = 6;
/// An `sk-` word at least this long is taken for a key (both vendors' keys are far longer).
const MIN_SK_CHARS: usize = 20;

/// Words after which the next word is a secret (`Authorization: Bearer X`, `x-api-key: X`,
/// `"api_key": "X"`).
const SECRET_BEFORE: [&str; 6] = [
    "bearer",
    "x-api-key",
    "api-key",
    "api_key",
    "apikey",
    "authorization",
];

fn word_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.' | '+' | '/' | '=')
}

/// `text` with `key` and anything key-like replaced by [`MARK`]: the key itself, words that
/// start with `sk-`, and the word after `Bearer`, `x-api-key`, `api_key` and the like.
pub fn redact(text: &str, key: Option<&str>) -> String {
    let text = match key.map(str::trim) {
        Some(k) if k.chars().count() >= MIN_KEY_CHARS => text.replace(k, MARK),
        _ => text.to_string(),
    };
    let mut out = String::with_capacity(text.len());
    // Whether the next word is a secret: set by a marker word, kept across separators.
    let mut secret_next = false;
    let mut rest = text.as_str();
    while let Some(c) = rest.chars().next() {
        if word_char(c) {
            let end = rest.find(|c: char| !word_char(c)).unwrap_or(rest.len());
            let (word, tail) = rest.split_at(end);
            // `=` and `/` belong to base64 keys, but also end `api_key=` and `Bearer=`.
            let bare = word.trim_end_matches(['=', ':']);
            let lower = bare.to_ascii_lowercase();
            // `api_key=VALUE` reads as one word: the marker and its value.
            let joined = word.split_once('=').filter(|(k, v)| {
                !v.is_empty() && SECRET_BEFORE.contains(&k.to_ascii_lowercase().as_str())
            });
            if let Some((k, _)) = joined {
                out.push_str(k);
                out.push('=');
                out.push_str(MARK);
                secret_next = false;
            } else if SECRET_BEFORE.contains(&lower.as_str()) {
                out.push_str(word);
                secret_next = true;
            } else if secret_next || (word.starts_with("sk-") && word.len() >= MIN_SK_CHARS) {
                out.push_str(MARK);
                secret_next = false;
            } else {
                out.push_str(word);
            }
            rest = tail;
        } else {
            // Separators between a marker and its value; anything else ends the pairing.
            if !(c.is_whitespace() || matches!(c, ':' | '"' | '\'' | '\\')) {
                secret_next = false;
            }
            out.push(c);
            rest = &rest[c.len_utf8()..];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const KEY: &str = "test-key-0123456789";

    #[test]
    fn the_key_and_key_like_words_are_replaced() {
        let cases = [
            // The configured key anywhere, even inside other text.
            (format!("bad key {KEY}!"), "bad key [redacted]!"),
            (format!("k={KEY}x"), "k=[redacted]x"),
            // Both vendors' key shape, not configured here.
            (
                "invalid sk-ant-api03-abcdefghijklmnop".into(),
                "invalid [redacted]",
            ),
            // Values after the header names servers echo.
            (
                "authorization: Bearer abc.def.ghi\nx-api-key: zzzz".into(),
                "authorization: Bearer [redacted]\nx-api-key: [redacted]",
            ),
            (
                r#"{"api_key": "hunter22", "model": "m"}"#.into(),
                r#"{"api_key": "[redacted]", "model": "m"}"#,
            ),
            (
                "api_key=hunter22&model=m".into(),
                "api_key=[redacted]&model=m",
            ),
        ];
        for (text, want) in cases {
            assert_eq!(redact(&text, Some(KEY)), want, "{text}");
        }
    }

    #[test]
    fn text_without_keys_is_unchanged() {
        for t in [
            "HTTP 500: overloaded, try again",
            "the model sk-short is unknown",
            "Bearer",
            "",
            "naïve ünïcode — fine",
        ] {
            assert_eq!(redact(t, Some(KEY)), t);
        }
        // A key too short to search for leaves ordinary words alone.
        assert_eq!(redact("ab cd ab", Some("ab")), "ab cd ab");
    }
}
