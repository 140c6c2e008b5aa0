//! Language step of the seed (§ "Language-driven object detection"): reduce a spoken command to
//! the key phrase naming the object ("Please grasp the orange drill" → "orange drill") and, when
//! said, the place target ("… and put it in the box" → "box").
//!
//! The grammar is deliberately small and closed:
//!
//! ```text
//! command := [please] verb [the|a|an] OBJECT [and place-verb it prep [the|a|an] PLACE] [please]
//!          | stop | cancel | abort
//! verb    := grasp | grab | pick up | pick | take | get
//! place-verb := put | place | drop | set | move
//! prep    := in | into | on | onto | to | inside
//! ```
//!
//! Guarantee: anything outside the grammar is an [`LanguageError`] with a reply text saying what is
//! understood; the parser never guesses an object, so an unclear command never moves the robot.

use lbrgrasp_shared::msg::PHRASE_MAX;

/// Largest number of words in an object or place phrase.
pub const MAX_PHRASE_WORDS: usize = 5;

/// A parsed command.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Command {
    /// Grasp `object`; place it at `place` (a named place from config) when given.
    Grasp {
        /// Object phrase for the vision query, lower case, e.g. "orange drill".
        object: String,
        /// Place phrase, e.g. "box"; `None` = the configured default place.
        place: Option<String>,
    },
    /// Stop the current task and hold.
    Stop,
}

/// Why a command was not understood.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum LanguageError {
    /// Empty or whitespace-only text.
    #[error("empty command; say e.g. \"grasp the orange drill\"")]
    Empty,
    /// No known verb at the start.
    #[error("not understood: \"{0}\"; say \"grasp the <object> [and put it in the <place>]\" or \"stop\"")]
    UnknownGrammar(String),
    /// The verb is there but no object follows.
    #[error("which object? say \"grasp the <object>\"")]
    MissingObject,
    /// The place clause is malformed.
    #[error("place not understood in \"{0}\"; say \"… and put it in the <place>\"")]
    BadPlace(String),
    /// A phrase is too long (words or bytes) to be an object name.
    #[error("phrase \"{0}\" is too long for an object name (at most {MAX_PHRASE_WORDS} words, {PHRASE_MAX} bytes)")]
    PhraseTooLong(String),
    /// A word contains characters that are not letters, digits or '-'.
    #[error("unexpected word \"{0}\"")]
    BadWord(String),
}

const VERBS: &[&[&str]] = &[
    &["pick", "up"],
    &["grasp"],
    &["grab"],
    &["pick"],
    &["take"],
    &["get"],
];
const PLACE_VERBS: &[&str] = &["put", "place", "drop", "set", "move"];
const PREPS: &[&str] = &["in", "into", "on", "onto", "to", "inside"];
const DETERMINERS: &[&str] = &["the", "a", "an"];
const STOP_WORDS: &[&str] = &["stop", "cancel", "abort", "halt"];

/// Parses a command; never guesses (see module doc).
pub fn parse(text: &str) -> Result<Command, LanguageError> {
    let cleaned: String = text
        .chars()
        .map(|c| match c {
            ',' | '.' | '!' | '?' | ';' | ':' | '"' => ' ',
            c => c.to_ascii_lowercase(),
        })
        .collect();
    let mut words: Vec<&str> = cleaned.split_whitespace().collect();
    if words.is_empty() {
        return Err(LanguageError::Empty);
    }
    // Politeness at either end carries no meaning.
    if words.first() == Some(&"please") {
        words.remove(0);
    }
    while words.len() > 1 && words.last() == Some(&"please") {
        words.pop();
    }
    if words.len() == 1 && words.first().is_some_and(|w| STOP_WORDS.contains(w)) {
        return Ok(Command::Stop);
    }
    let rest = VERBS
        .iter()
        .find_map(|v| words.strip_prefix(*v))
        .ok_or_else(|| LanguageError::UnknownGrammar(text.trim().to_string()))?;
    // Split at "and <place-verb>"; any other "and" is part of neither phrase and is refused.
    let (object_words, place_words) = match rest.iter().position(|w| *w == "and") {
        Some(i) => {
            let (o, p) = rest.split_at(i);
            (o, Some(p.get(1..).unwrap_or(&[])))
        }
        None => (rest, None),
    };
    let object = phrase(object_words)?.ok_or(LanguageError::MissingObject)?;
    let place = match place_words {
        None => None,
        Some(p) => Some(
            place_phrase(p).ok_or_else(|| LanguageError::BadPlace(text.trim().to_string()))??,
        ),
    };
    Ok(Command::Grasp { object, place })
}

/// "put it in the box" → "box". `None` when the clause is malformed.
fn place_phrase(words: &[&str]) -> Option<Result<String, LanguageError>> {
    let (verb, rest) = words.split_first()?;
    if !PLACE_VERBS.contains(verb) {
        return None;
    }
    let rest = match rest.split_first() {
        Some((&"it", r)) | Some((&"them", r)) => r,
        _ => rest,
    };
    let (prep, rest) = rest.split_first()?;
    if !PREPS.contains(prep) {
        return None;
    }
    match phrase(rest) {
        Ok(Some(p)) => Some(Ok(p)),
        Ok(None) => None,
        Err(e) => Some(Err(e)),
    }
}

/// An object or place phrase in the form [`parse`] gives it: lower case, single spaces, a
/// leading determiner dropped ("The  Scale " → "scale"); for keys of configured tables.
pub fn canonical_phrase(text: &str) -> String {
    let lower = text.to_ascii_lowercase();
    let words: Vec<&str> = lower.split_whitespace().collect();
    strip_determiner(&words).join(" ")
}

/// The words without a leading determiner.
fn strip_determiner<'a, 'w>(words: &'a [&'w str]) -> &'a [&'w str] {
    match words.split_first() {
        Some((d, r)) if DETERMINERS.contains(d) => r,
        _ => words,
    }
}

/// Drops a leading determiner and checks the words; `Ok(None)` when nothing is left.
fn phrase(words: &[&str]) -> Result<Option<String>, LanguageError> {
    let words = strip_determiner(words);
    if words.is_empty() {
        return Ok(None);
    }
    if let Some(bad) = words
        .iter()
        .find(|w| !w.chars().all(|c| c.is_alphanumeric() || c == '-'))
    {
        return Err(LanguageError::BadWord((*bad).to_string()));
    }
    let p = words.join(" ");
    if words.len() > MAX_PHRASE_WORDS || p.len() > PHRASE_MAX {
        return Err(LanguageError::PhraseTooLong(p));
    }
    Ok(Some(p))
}
