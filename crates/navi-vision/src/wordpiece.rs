//! BERT word-piece tokenisation from a user-supplied `vocab.txt`, as the text side of
//! GroundingDINO expects it (the `bert-base-uncased` vocabulary).
//!
//! Two stages, as in the original BERT tokenizer:
//! 1. basic: drop NUL, U+FFFD and control/format characters, turn whitespace into
//!    spaces, put spaces around CJK ideographs, lower-case and strip accents (NFD,
//!    then drop non-spacing marks) when `lower_case`, split on whitespace, and split
//!    every punctuation character into a token of its own;
//! 2. word-piece: greedy longest-match-first against the vocabulary, continuation
//!    pieces prefixed with `##`; a word longer than [`MAX_WORD_CHARS`] characters, or
//!    one with a part no vocabulary entry matches, becomes a single `[UNK]`.
//!
//! The vocabulary file has one token per line; the line number (from 0) is the id.
//! Never loads anything from the network.

use std::collections::HashMap;
use unicode_normalization::UnicodeNormalization;
use unicode_properties::{GeneralCategory, GeneralCategoryGroup, UnicodeGeneralCategory};

/// Words longer than this many characters become `[UNK]` (BERT's limit).
pub const MAX_WORD_CHARS: usize = 100;
/// Largest vocabulary accepted, entries (bert-base-uncased has 30 522).
pub const MAX_VOCAB_ENTRIES: usize = 1_000_000;
/// Largest vocabulary file accepted, bytes.
pub const MAX_VOCAB_BYTES: usize = 16 * 1024 * 1024;
/// Longest text tokenised, bytes: longer input is refused, not truncated.
pub const MAX_TEXT_BYTES: usize = 64 * 1024;

pub const UNK_TOKEN: &str = "[UNK]";
pub const CLS_TOKEN: &str = "[CLS]";
pub const SEP_TOKEN: &str = "[SEP]";

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WordPieceError {
    #[error("vocabulary is empty")]
    EmptyVocabulary,
    #[error("vocabulary is {bytes} bytes, more than the {max} byte limit")]
    VocabularyTooLarge { bytes: usize, max: usize },
    #[error("vocabulary has {entries} entries, more than the {max} entry limit")]
    TooManyEntries { entries: usize, max: usize },
    #[error("vocabulary lacks the token {0:?}")]
    MissingToken(String),
    #[error("text is {bytes} bytes, more than the {max} byte limit")]
    TextTooLong { bytes: usize, max: usize },
}

/// A word-piece tokenizer over one vocabulary.
#[derive(Debug, Clone)]
pub struct WordPiece {
    vocab: HashMap<String, u32>,
    unk_id: u32,
    lower_case: bool,
}

/// One word piece and its vocabulary id.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Piece {
    pub text: String,
    pub id: u32,
}

impl WordPiece {
    /// Parses `vocab.txt` (one token per line, `\n` or `\r\n`). `lower_case` is true
    /// for uncased vocabularies such as GroundingDINO's. The vocabulary must contain
    /// `[UNK]`. A token listed twice keeps its last line, as the reference loader does.
    pub fn from_vocab_txt(text: &str, lower_case: bool) -> Result<Self, WordPieceError> {
        if text.len() > MAX_VOCAB_BYTES {
            return Err(WordPieceError::VocabularyTooLarge {
                bytes: text.len(),
                max: MAX_VOCAB_BYTES,
            });
        }
        let mut vocab = HashMap::new();
        for (id, line) in text.lines().enumerate() {
            if id >= MAX_VOCAB_ENTRIES {
                return Err(WordPieceError::TooManyEntries {
                    entries: text.lines().count(),
                    max: MAX_VOCAB_ENTRIES,
                });
            }
            let token = line.strip_suffix('\r').unwrap_or(line);
            vocab.insert(token.to_string(), id as u32);
        }
        if vocab.is_empty() {
            return Err(WordPieceError::EmptyVocabulary);
        }
        let unk_id = *vocab
            .get(UNK_TOKEN)
            .ok_or_else(|| WordPieceError::MissingToken(UNK_TOKEN.into()))?;
        Ok(WordPiece {
            vocab,
            unk_id,
            lower_case,
        })
    }

    /// The id of `token` as written in the vocabulary (no normalisation).
    pub fn id(&self, token: &str) -> Option<u32> {
        self.vocab.get(token).copied()
    }

    /// The id of `token`, or [`WordPieceError::MissingToken`].
    pub fn require(&self, token: &str) -> Result<u32, WordPieceError> {
        self.id(token)
            .ok_or_else(|| WordPieceError::MissingToken(token.to_string()))
    }

    /// Whether text is lower-cased and accent-stripped before matching.
    pub fn lower_case(&self) -> bool {
        self.lower_case
    }

    pub fn unk_id(&self) -> u32 {
        self.unk_id
    }

    /// Number of distinct tokens.
    pub fn len(&self) -> usize {
        self.vocab.len()
    }

    pub fn is_empty(&self) -> bool {
        self.vocab.is_empty()
    }

    /// The basic stage only: cleaned, optionally lower-cased and accent-stripped words
    /// and punctuation characters.
    pub fn basic_tokens(&self, text: &str) -> Result<Vec<String>, WordPieceError> {
        if text.len() > MAX_TEXT_BYTES {
            return Err(WordPieceError::TextTooLong {
                bytes: text.len(),
                max: MAX_TEXT_BYTES,
            });
        }
        let mut cleaned = String::with_capacity(text.len() + 8);
        for c in text.chars() {
            if c == '\0' || c == '\u{FFFD}' || is_control(c) {
                continue;
            }
            if is_whitespace(c) {
                cleaned.push(' ');
            } else if is_cjk(c) {
                cleaned.push(' ');
                cleaned.push(c);
                cleaned.push(' ');
            } else {
                cleaned.push(c);
            }
        }
        let cleaned: String = cleaned.nfc().collect();
        let mut out = Vec::new();
        for word in cleaned.split(is_whitespace).filter(|w| !w.is_empty()) {
            let word = if self.lower_case {
                word.to_lowercase()
                    .nfd()
                    .filter(|c| c.general_category() != GeneralCategory::NonspacingMark)
                    .collect()
            } else {
                word.to_string()
            };
            let mut current = String::new();
            for c in word.chars() {
                if is_punctuation(c) {
                    if !current.is_empty() {
                        out.push(std::mem::take(&mut current));
                    }
                    out.push(c.to_string());
                } else {
                    current.push(c);
                }
            }
            if !current.is_empty() {
                out.push(current);
            }
        }
        Ok(out)
    }

    /// Word pieces of `text` with their ids (no `[CLS]`/`[SEP]`).
    pub fn pieces(&self, text: &str) -> Result<Vec<Piece>, WordPieceError> {
        let mut out = Vec::new();
        for word in self.basic_tokens(text)? {
            self.word_pieces(&word, &mut out);
        }
        Ok(out)
    }

    /// Word-piece strings of `text` (no `[CLS]`/`[SEP]`).
    pub fn tokenize(&self, text: &str) -> Result<Vec<String>, WordPieceError> {
        Ok(self.pieces(text)?.into_iter().map(|p| p.text).collect())
    }

    /// Ids of `text` (no `[CLS]`/`[SEP]`).
    pub fn encode(&self, text: &str) -> Result<Vec<u32>, WordPieceError> {
        Ok(self.pieces(text)?.into_iter().map(|p| p.id).collect())
    }

    fn word_pieces(&self, word: &str, out: &mut Vec<Piece>) {
        let unk = || Piece {
            text: UNK_TOKEN.to_string(),
            id: self.unk_id,
        };
        if word.chars().count() > MAX_WORD_CHARS {
            out.push(unk());
            return;
        }
        // Char boundaries, including the end.
        let bounds: Vec<usize> = word
            .char_indices()
            .map(|(i, _)| i)
            .chain(std::iter::once(word.len()))
            .collect();
        let mut found = Vec::new();
        let mut candidate = String::with_capacity(word.len() + 2);
        let mut start = 0usize; // index into bounds
        while start + 1 < bounds.len() {
            let mut matched = None;
            for end in (start + 1..bounds.len()).rev() {
                candidate.clear();
                if start > 0 {
                    candidate.push_str("##");
                }
                candidate.push_str(&word[bounds[start]..bounds[end]]);
                if let Some(&id) = self.vocab.get(candidate.as_str()) {
                    matched = Some((end, id));
                    break;
                }
            }
            match matched {
                Some((end, id)) => {
                    found.push(Piece {
                        text: candidate.clone(),
                        id,
                    });
                    start = end;
                }
                None => {
                    out.push(unk());
                    return;
                }
            }
        }
        out.extend(found);
    }
}

/// BERT's whitespace: space, tab, newline, carriage return and the space separators.
fn is_whitespace(c: char) -> bool {
    matches!(c, ' ' | '\t' | '\n' | '\r') || c.general_category() == GeneralCategory::SpaceSeparator
}

/// BERT's control characters: every "C" category except tab, newline and return.
fn is_control(c: char) -> bool {
    if matches!(c, '\t' | '\n' | '\r') {
        return false;
    }
    c.general_category_group() == GeneralCategoryGroup::Other
}

/// ASCII symbols count as punctuation (as in BERT), and every Unicode "P" category.
fn is_punctuation(c: char) -> bool {
    let cp = c as u32;
    (33..=47).contains(&cp)
        || (58..=64).contains(&cp)
        || (91..=96).contains(&cp)
        || (123..=126).contains(&cp)
        || c.general_category_group() == GeneralCategoryGroup::Punctuation
}

/// The CJK Unified Ideographs blocks BERT splits character by character.
fn is_cjk(c: char) -> bool {
    matches!(c as u32,
        0x4E00..=0x9FFF
        | 0x3400..=0x4DBF
        | 0x20000..=0x2A6DF
        | 0x2A700..=0x2B73F
        | 0x2B740..=0x2B81F
        | 0x2B820..=0x2CEAF
        | 0xF900..=0xFAFF
        | 0x2F800..=0x2FA1F)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small uncased vocabulary; ids are the line numbers.
    const VOCAB: &str = "[PAD]\n[UNK]\n[CLS]\n[SEP]\n.\n,\n!\n?\n'\nthe\ncat\ndog\nun\n##aff\n##able\nrun\n##ning\nchair\n##s\ncafe\nnaive\nwooden\ndoor\n中\n文\n-\n";

    fn tok() -> WordPiece {
        WordPiece::from_vocab_txt(VOCAB, true).expect("vocab")
    }

    #[test]
    fn hand_checked_examples() {
        let t = tok();
        // (input, expected pieces), checked by hand against the rules above.
        let table: &[(&str, &[&str])] = &[
            ("cat . dog .", &["cat", ".", "dog", "."]),
            ("The Cat", &["the", "cat"]),
            ("unaffable", &["un", "##aff", "##able"]),
            ("running chairs", &["run", "##ning", "chair", "##s"]),
            // Accents stripped after lower-casing.
            ("Café NAÏVE", &["cafe", "naive"]),
            // Punctuation splits inside words; apostrophes too.
            ("dog's,cat!", &["dog", "'", "[UNK]", ",", "cat", "!"]),
            // A word with an unmatched part is one [UNK], not a partial match.
            ("unaffablex", &["[UNK]"]),
            ("zebra", &["[UNK]"]),
            // CJK ideographs are split one by one.
            ("中文", &["中", "文"]),
            // Control characters vanish, odd whitespace separates.
            (
                "wooden\u{0007}\u{00A0}door\tcat\u{200B}",
                &["wooden", "door", "cat"],
            ),
            ("wooden-door", &["wooden", "-", "door"]),
            ("", &[]),
            ("   \n ", &[]),
        ];
        for (input, expected) in table {
            let got = t.tokenize(input).expect("tokenize");
            assert_eq!(&got, expected, "input {input:?}");
        }
    }

    #[test]
    fn ids_are_line_numbers() {
        let t = tok();
        assert_eq!(t.encode("the cat .").expect("encode"), vec![9, 10, 4]);
        assert_eq!(
            t.encode("unaffable zebra").expect("encode"),
            vec![12, 13, 14, 1]
        );
        assert_eq!(t.id("[CLS]"), Some(2));
        assert_eq!(t.unk_id(), 1);
        let crlf = WordPiece::from_vocab_txt("[UNK]\r\ncat\r\n", true).expect("crlf");
        assert_eq!(crlf.encode("cat").expect("encode"), vec![1]);
    }

    #[test]
    fn long_words_are_unknown() {
        let t = tok();
        // 101 characters that would otherwise match piece by piece.
        let mut v = String::from("[UNK]\na\n##a\n");
        v.push_str("b\n");
        let t2 = WordPiece::from_vocab_txt(&v, true).expect("vocab");
        let ok = "a".repeat(MAX_WORD_CHARS);
        assert_eq!(t2.tokenize(&ok).expect("ok").len(), MAX_WORD_CHARS);
        let long = "a".repeat(MAX_WORD_CHARS + 1);
        assert_eq!(t2.tokenize(&long).expect("long"), vec!["[UNK]"]);
        assert_eq!(t.tokenize("cat").expect("cat"), vec!["cat"]);
    }

    #[test]
    fn cased_mode_keeps_case_and_accents() {
        let t = WordPiece::from_vocab_txt("[UNK]\nCafé\ncafe\n", false).expect("vocab");
        assert_eq!(t.tokenize("Café").expect("t"), vec!["Café"]);
        assert_eq!(t.tokenize("cafe").expect("t"), vec!["cafe"]);
    }

    #[test]
    fn bad_vocabularies_and_inputs_are_refused() {
        assert_eq!(
            WordPiece::from_vocab_txt("", true).expect_err("empty"),
            WordPieceError::EmptyVocabulary
        );
        assert_eq!(
            WordPiece::from_vocab_txt("cat\ndog\n", true).expect_err("no unk"),
            WordPieceError::MissingToken("[UNK]".into())
        );
        let t = tok();
        assert!(matches!(
            t.tokenize(&"a ".repeat(MAX_TEXT_BYTES)),
            Err(WordPieceError::TextTooLong { .. })
        ));
        assert_eq!(
            t.require("[MASK]").expect_err("missing"),
            WordPieceError::MissingToken("[MASK]".into())
        );
    }
}
