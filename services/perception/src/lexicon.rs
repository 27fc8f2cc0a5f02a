//! Free-text phrases onto model classes: "the wooden door" -> door, "the couch" ->
//! sofa, "bottom of the stairs" -> stairs, "the table with the lamp" -> a table.
//!
//! A phrase is normalised (lower case, punctuation dropped, plurals singularised),
//! matched greedily against the lexicon (longest entry first, so "dining room
//! table" beats "dining room" and "pool table" beats "table"), then cut into chunks at
//! prepositions, conjunctions and relative words. The first chunk that has a noun
//! gives the head: its last word that is neither a determiner nor an attribute.
//! "X of Y" where X is a part or position ("bottom", "corner", "set", "flight") is
//! about Y. Colour, material, size and position words, and unknown modifiers before
//! the head, are kept as attributes; they never change the class.
//!
//! A head that is a room ("the kitchen"), a known thing without a class ("window",
//! "pool table") or an unknown word is unmapped: reported, never guessed.

use std::collections::HashMap;
use std::sync::OnceLock;

/// What a lexicon entry denotes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Sense {
    /// One or more model classes (label names as the simulator spells them).
    Classes(&'static [&'static str]),
    /// A room: SceneLabels describes rooms, Detect does not find them.
    Room,
    /// A known thing with no class: unmapped, and it keeps a shorter entry inside
    /// it ("table" in "pool table") from guessing.
    NoClass,
    /// A part or position of something else: in "X of Y" the phrase is about Y.
    Relational,
}

use Sense::{Classes as C, NoClass as N, Relational as P, Room as R};

const DOOR: Sense = C(&["door"]);
const STAIRS: Sense = C(&["stairs"]);
const TABLE: Sense = C(&["dining_table", "coffee_table", "desk"]);
const SOFA: Sense = C(&["sofa"]);
const CHAIR: Sense = C(&["chair"]);
const ARMCHAIR: Sense = C(&["armchair"]);
const COUNTER: Sense = C(&["counter"]);
const CABINET: Sense = C(&["cabinet"]);
const PLANT: Sense = C(&["plant"]);
const PAINTING: Sense = C(&["painting"]);
const RUG: Sense = C(&["rug"]);
const LAMP: Sense = C(&["lamp"]);
const STOVE: Sense = C(&["stove"]);
const FRIDGE: Sense = C(&["fridge"]);
const SINK: Sense = C(&["sink"]);
const BATHTUB: Sense = C(&["bathtub"]);
const TV: Sense = C(&["tv"]);
const WASHER: Sense = C(&["washing_machine"]);
const COFFEE_TABLE: Sense = C(&["coffee_table"]);
const DINING_TABLE: Sense = C(&["dining_table"]);
const BOOKSHELF: Sense = C(&["bookshelf"]);
const SHELF: Sense = C(&["shelf"]);
const WARDROBE: Sense = C(&["wardrobe"]);
const CLOCK: Sense = C(&["clock"]);
const DESK: Sense = C(&["desk"]);
const BED: Sense = C(&["bed"]);
const TOILET: Sense = C(&["toilet"]);
const FLOOR: Sense = C(&["floor"]);
const WALL: Sense = C(&["wall"]);
const CEILING: Sense = C(&["ceiling"]);

/// Entries in singular form, words separated by one space.
const ENTRIES: &[(&str, Sense)] = &[
    // structure
    ("floor", FLOOR),
    ("ground", FLOOR),
    ("flooring", FLOOR),
    ("floorboard", FLOOR),
    ("wall", WALL),
    ("ceiling", CEILING),
    // doors and openings (the label covers leaves, frames, doorways, archways)
    ("door", DOOR),
    ("doorway", DOOR),
    ("door way", DOOR),
    ("doorframe", DOOR),
    ("door frame", DOOR),
    ("archway", DOOR),
    ("arch way", DOOR),
    ("arch", DOOR),
    ("entrance", DOOR),
    ("entry", DOOR),
    ("entryway", DOOR),
    ("entry way", DOOR),
    ("exit", DOOR),
    ("threshold", DOOR),
    ("opening", DOOR),
    ("french door", DOOR),
    ("double door", DOOR),
    ("sliding door", DOOR),
    // stairs
    ("stair", STAIRS),
    ("staircase", STAIRS),
    ("stair case", STAIRS),
    ("stairway", STAIRS),
    ("stair way", STAIRS),
    ("stairwell", STAIRS),
    ("stair well", STAIRS),
    ("step", STAIRS),
    // seating
    ("sofa", SOFA),
    ("couch", SOFA),
    ("settee", SOFA),
    ("loveseat", SOFA),
    ("love seat", SOFA),
    ("sectional", SOFA),
    ("armchair", ARMCHAIR),
    ("arm chair", ARMCHAIR),
    ("recliner", ARMCHAIR),
    ("easy chair", ARMCHAIR),
    ("club chair", ARMCHAIR),
    ("wingback", ARMCHAIR),
    ("wingback chair", ARMCHAIR),
    ("chair", CHAIR),
    ("stool", CHAIR),
    ("barstool", CHAIR),
    ("bar stool", CHAIR),
    ("seat", CHAIR),
    // tables
    ("table", TABLE),
    ("dining table", DINING_TABLE),
    ("dinning table", DINING_TABLE),
    ("dining room table", DINING_TABLE),
    ("dinning room table", DINING_TABLE),
    ("kitchen table", DINING_TABLE),
    ("coffee table", COFFEE_TABLE),
    ("end table", COFFEE_TABLE),
    ("side table", COFFEE_TABLE),
    ("cocktail table", COFFEE_TABLE),
    ("tea table", COFFEE_TABLE),
    ("desk", DESK),
    ("writing desk", DESK),
    ("computer desk", DESK),
    // kitchen
    ("counter", COUNTER),
    ("countertop", COUNTER),
    ("counter top", COUNTER),
    ("kitchen counter", COUNTER),
    ("worktop", COUNTER),
    ("island", COUNTER),
    ("kitchen island", COUNTER),
    ("bar", COUNTER),
    ("breakfast bar", COUNTER),
    ("fridge", FRIDGE),
    ("refrigerator", FRIDGE),
    ("refridgerator", FRIDGE),
    ("freezer", FRIDGE),
    ("stove", STOVE),
    ("oven", STOVE),
    ("range", STOVE),
    ("cooker", STOVE),
    ("cooktop", STOVE),
    ("stovetop", STOVE),
    ("stove top", STOVE),
    ("hob", STOVE),
    ("sink", SINK),
    ("basin", SINK),
    ("washbasin", SINK),
    ("wash basin", SINK),
    // bathroom
    ("toilet", TOILET),
    ("wc", TOILET),
    ("commode", TOILET),
    ("bathtub", BATHTUB),
    ("bath tub", BATHTUB),
    ("tub", BATHTUB),
    ("bath", BATHTUB),
    // storage
    ("bookshelf", BOOKSHELF),
    ("book shelf", BOOKSHELF),
    ("bookcase", BOOKSHELF),
    ("book case", BOOKSHELF),
    ("shelf", SHELF),
    ("shelving", SHELF),
    ("shelving unit", SHELF),
    ("wardrobe", WARDROBE),
    ("closet", WARDROBE),
    ("armoire", WARDROBE),
    ("cabinet", CABINET),
    ("cupboard", CABINET),
    ("dresser", CABINET),
    ("drawer", CABINET),
    ("chest of drawer", CABINET),
    ("hutch", CABINET),
    ("sideboard", CABINET),
    ("credenza", CABINET),
    ("cabinetry", CABINET),
    // the rest of the object classes
    ("bed", BED),
    ("bunk bed", BED),
    ("plant", PLANT),
    ("houseplant", PLANT),
    ("house plant", PLANT),
    ("potted plant", PLANT),
    ("flower", PLANT),
    ("flower pot", PLANT),
    ("flowerpot", PLANT),
    ("plant pot", PLANT),
    ("tree", PLANT),
    ("fern", PLANT),
    ("palm", PLANT),
    ("cactus", PLANT),
    ("shrub", PLANT),
    ("tv", TV),
    ("television", TV),
    ("telly", TV),
    ("tv screen", TV),
    ("tv set", TV),
    ("flat screen", TV),
    ("flatscreen", TV),
    ("painting", PAINTING),
    ("picture", PAINTING),
    ("picture frame", PAINTING),
    ("photo", PAINTING),
    ("photograph", PAINTING),
    ("poster", PAINTING),
    ("artwork", PAINTING),
    ("art", PAINTING),
    ("wall art", PAINTING),
    ("portrait", PAINTING),
    ("canvas", PAINTING),
    ("lamp", LAMP),
    ("floor lamp", LAMP),
    ("table lamp", LAMP),
    ("desk lamp", LAMP),
    ("lampshade", LAMP),
    ("lamp shade", LAMP),
    ("rug", RUG),
    ("carpet", RUG),
    ("mat", RUG),
    ("doormat", RUG),
    ("runner", RUG),
    ("washing machine", WASHER),
    ("washer", WASHER),
    ("dryer", WASHER),
    ("laundry machine", WASHER),
    ("washer and dryer", WASHER),
    ("clock", CLOCK),
    // rooms: SceneLabels' business
    ("room", R),
    ("area", R),
    ("bedroom", R),
    ("bed room", R),
    ("master bedroom", R),
    ("guest room", R),
    ("kitchen", R),
    ("kitchenette", R),
    ("bathroom", R),
    ("bath room", R),
    ("restroom", R),
    ("washroom", R),
    ("powder room", R),
    ("living room", R),
    ("living area", R),
    ("sitting room", R),
    ("sitting area", R),
    ("family room", R),
    ("lounge", R),
    ("den", R),
    ("tv room", R),
    ("dining room", R),
    ("dinning room", R),
    ("dining area", R),
    ("hallway", R),
    ("hall", R),
    ("corridor", R),
    ("passageway", R),
    ("office", R),
    ("study", R),
    ("library", R),
    ("storage", R),
    ("storage room", R),
    ("pantry", R),
    ("laundry", R),
    ("laundry room", R),
    ("utility room", R),
    ("entrance hall", R),
    ("entry hall", R),
    ("foyer", R),
    ("lobby", R),
    ("vestibule", R),
    ("landing", R),
    ("stair landing", R),
    ("gym", R),
    ("exercise room", R),
    ("fitness room", R),
    ("fitness area", R),
    ("garage", R),
    ("basement", R),
    ("attic", R),
    ("balcony", R),
    ("patio", R),
    ("porch", R),
    ("terrace", R),
    ("upstairs", R),
    ("downstairs", R),
    ("sauna", R),
    ("nursery", R),
    ("playroom", R),
    // known things without a class
    ("window", N),
    ("bay window", N),
    ("curtain", N),
    ("blind", N),
    ("mirror", N),
    ("piano", N),
    ("fireplace", N),
    ("mantel", N),
    ("pool", N),
    ("pool table", N),
    ("billiards table", N),
    ("billiard table", N),
    ("ping pong table", N),
    ("foosball table", N),
    ("nightstand", N),
    ("night stand", N),
    ("bedside table", N),
    ("treadmill", N),
    ("sculpture", N),
    ("statue", N),
    ("vase", N),
    ("microwave", N),
    ("dishwasher", N),
    ("thermostat", N),
    ("fire extinguisher", N),
    ("column", N),
    ("pillar", N),
    ("post", N),
    ("railing", N),
    ("banister", N),
    ("handrail", N),
    ("rail", N),
    ("chandelier", N),
    ("light fixture", N),
    ("sconce", N),
    ("fan", N),
    ("ceiling fan", N),
    ("pillow", N),
    ("cushion", N),
    ("towel", N),
    ("shower", N),
    ("hot tub", N),
    ("jacuzzi", N),
    ("bench", N),
    ("ottoman", N),
    ("frame", N),
    ("radiator", N),
    ("computer", N),
    ("monitor", N),
    ("grill", N),
    ("escalator", N),
    ("elevator", N),
    ("person", N),
    ("handle", N),
    ("knob", N),
    // parts and positions
    ("bottom", P),
    ("top", P),
    ("foot", P),
    ("end", P),
    ("side", P),
    ("edge", P),
    ("corner", P),
    ("front", P),
    ("back", P),
    ("middle", P),
    ("center", P),
    ("centre", P),
    ("base", P),
    ("part", P),
    ("set", P),
    ("pair", P),
    ("flight", P),
    ("row", P),
    ("rest", P),
    ("left", P),
    ("right", P),
];

/// Dropped, never attributes.
const DETERMINERS: &[&str] = &[
    "the", "a", "an", "this", "that", "these", "those", "some", "any", "my", "your", "its", "our",
    "their", "his", "her", "another", "each", "every", "all", "both", "few", "several", "many",
    "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten", "couple",
    "such", "only", "very", "same", "just", "other", "there", "here", "is", "are", "it", "you",
    "see", "s",
];

/// Kept as attributes; they never choose the class.
const ATTRIBUTES: &[&str] = &[
    // colour
    "white",
    "black",
    "red",
    "green",
    "blue",
    "yellow",
    "brown",
    "grey",
    "gray",
    "beige",
    "orange",
    "pink",
    "purple",
    "tan",
    "cream",
    "gold",
    "golden",
    "silver",
    "dark",
    "light",
    "pale",
    "bright",
    "colorful",
    "colourful",
    "striped",
    "patterned",
    "navy",
    "maroon",
    "teal",
    "turquoise",
    "ivory",
    // material
    "wooden",
    "wood",
    "glass",
    "metal",
    "metallic",
    "marble",
    "stone",
    "leather",
    "fabric",
    "tile",
    "tiled",
    "brick",
    "granite",
    "plastic",
    "steel",
    "stainless",
    "velvet",
    "wicker",
    "iron",
    "concrete",
    "frosted",
    "mirrored",
    "carpeted",
    "upholstered",
    "oak",
    "pine",
    "bamboo",
    "ceramic",
    "porcelain",
    "chrome",
    "sisal",
    // size, shape, state
    "large",
    "big",
    "small",
    "little",
    "tiny",
    "huge",
    "tall",
    "short",
    "long",
    "wide",
    "narrow",
    "round",
    "square",
    "rectangular",
    "open",
    "opened",
    "closed",
    "shut",
    "double",
    "single",
    "empty",
    "old",
    "new",
    "modern",
    "antique",
    "low",
    "high",
    "sliding",
    "arched",
    "folding",
    "framed",
    "potted",
    "main",
    "hanging",
    // order and position
    "first",
    "second",
    "third",
    "fourth",
    "fifth",
    "last",
    "next",
    "nearest",
    "closest",
    "near",
    "far",
    "farthest",
    "furthest",
    "leftmost",
    "rightmost",
    "middle",
    "opposite",
    "upper",
    "lower",
    "inner",
    "outer",
    "front",
    "back",
];

/// Words that end a chunk.
const SEPARATORS: &[&str] = &[
    "with",
    "by",
    "near",
    "next",
    "beside",
    "besides",
    "behind",
    "under",
    "underneath",
    "below",
    "beneath",
    "above",
    "over",
    "on",
    "in",
    "inside",
    "at",
    "to",
    "toward",
    "towards",
    "from",
    "into",
    "onto",
    "across",
    "along",
    "past",
    "passed",
    "between",
    "around",
    "through",
    "opposite",
    "against",
    "for",
    "where",
    "which",
    "who",
    "whose",
    "and",
    "or",
    "but",
    "then",
    "before",
    "after",
    "beyond",
    "outside",
    "within",
    "of",
    "up",
    "down",
    "out",
    "off",
    "than",
    "like",
    "leading",
    "facing",
    "close",
];

/// Words singularisation leaves alone.
const KEEP_FORM: &[&str] = &[
    "its",
    "his",
    "has",
    "was",
    "gas",
    "bus",
    "yes",
    "this",
    "thus",
    "us",
    "plus",
    "is",
    "canvas",
    "series",
    "upstairs",
    "downstairs",
    "always",
    "across",
    "towards",
    "perhaps",
    "glass",
    "billiards",
    "sisal",
    "lens",
    "atlas",
    "cactus",
    "bias",
    "does",
];

fn singular(t: &str) -> String {
    if t.len() < 3 || KEEP_FORM.contains(&t) {
        return t.to_string();
    }
    match t {
        "shelves" => return "shelf".into(),
        "bookshelves" => return "bookshelf".into(),
        "leaves" => return "leaf".into(),
        "people" => return "person".into(),
        "feet" => return "foot".into(),
        "cacti" => return "cactus".into(),
        _ => {}
    }
    if let Some(stem) = t.strip_suffix("ies")
        && stem.len() >= 2
    {
        return format!("{stem}y");
    }
    for suffix in ["ches", "shes", "xes", "sses", "zes"] {
        if t.ends_with(suffix) {
            return t[..t.len() - 2].to_string();
        }
    }
    if t.ends_with("ss") || t.ends_with("us") || t.ends_with("is") {
        return t.to_string();
    }
    match t.strip_suffix('s') {
        Some(stem) => stem.to_string(),
        None => t.to_string(),
    }
}

/// Lower case, punctuation out, plurals singular (function words keep their form).
fn tokens(phrase: &str) -> Vec<String> {
    let lower = phrase.to_lowercase().replace(['.', '\''], "");
    lower
        .split(|c: char| !c.is_alphanumeric())
        .filter(|t| !t.is_empty())
        .map(|t| {
            if t.chars().all(|c| c.is_ascii_digit()) {
                "one".to_string()
            } else if DETERMINERS.contains(&t) || SEPARATORS.contains(&t) || ATTRIBUTES.contains(&t)
            {
                t.to_string()
            } else {
                singular(t)
            }
        })
        .collect()
}

struct Lexicon {
    entries: HashMap<String, Sense>,
    longest: usize,
}

fn lexicon() -> &'static Lexicon {
    static LEX: OnceLock<Lexicon> = OnceLock::new();
    LEX.get_or_init(|| Lexicon {
        entries: ENTRIES
            .iter()
            .map(|(k, s)| ((*k).to_string(), *s))
            .collect(),
        longest: ENTRIES
            .iter()
            .map(|(k, _)| k.split(' ').count())
            .max()
            .unwrap_or(1),
    })
}

/// One word or lexicon entry of a phrase.
#[derive(Debug, Clone)]
struct Item {
    text: String,
    sense: Option<Sense>,
}

/// Greedy longest-first segmentation into entries and loose words.
fn items(tokens: &[String]) -> Vec<Item> {
    let lex = lexicon();
    let mut out = Vec::new();
    let mut i = 0;
    while i < tokens.len() {
        let mut hit = None;
        for n in (1..=lex.longest.min(tokens.len() - i)).rev() {
            let key = tokens[i..i + n].join(" ");
            // A word that is also an attribute or separator is an entry only inside
            // a longer entry ("kitchen counter", "front door" stay two words).
            if n == 1 && is_function_word(&key) && !matches!(lex.entries.get(&key), Some(P)) {
                continue;
            }
            if let Some(s) = lex.entries.get(&key) {
                hit = Some((n, key, *s));
                break;
            }
        }
        match hit {
            Some((n, text, sense)) => {
                out.push(Item {
                    text,
                    sense: Some(sense),
                });
                i += n;
            }
            None => {
                out.push(Item {
                    text: tokens[i].clone(),
                    sense: None,
                });
                i += 1;
            }
        }
    }
    out
}

fn is_function_word(t: &str) -> bool {
    DETERMINERS.contains(&t) || ATTRIBUTES.contains(&t) || SEPARATORS.contains(&t)
}

/// Why a phrase maps to no class.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unmapped {
    /// Nothing but function words.
    NoNoun,
    /// The head is a room ("the kitchen").
    Room,
    /// The head is a known thing the model has no class for ("window").
    NoClass,
    /// The head is a word the lexicon does not know.
    Unknown,
    /// A position without an object ("the corner").
    PositionOnly,
    /// The lexicon's classes for the head are not among the backend's.
    NotInModel,
}

/// What a phrase resolves to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Resolution {
    Mapped {
        /// The head as matched, e.g. "kitchen counter", "couch".
        head: String,
        /// The classes it may be (one for most heads; "table" is any table).
        classes: Vec<&'static str>,
        /// Colour, material, size, position words and modifiers of the head.
        attributes: Vec<String>,
    },
    Unmapped {
        head: Option<String>,
        why: Unmapped,
    },
}

impl Resolution {
    pub fn classes(&self) -> &[&'static str] {
        match self {
            Resolution::Mapped { classes, .. } => classes,
            Resolution::Unmapped { .. } => &[],
        }
    }

    /// Keeps only the classes `known` contains; none left is `NotInModel`.
    pub fn restrict_to(self, known: &[String]) -> Resolution {
        match self {
            Resolution::Mapped {
                head,
                classes,
                attributes,
            } => {
                let kept: Vec<&'static str> = classes
                    .into_iter()
                    .filter(|c| known.iter().any(|k| k == c))
                    .collect();
                if kept.is_empty() {
                    Resolution::Unmapped {
                        head: Some(head),
                        why: Unmapped::NotInModel,
                    }
                } else {
                    Resolution::Mapped {
                        head,
                        classes: kept,
                        attributes,
                    }
                }
            }
            u => u,
        }
    }
}

/// Resolves a phrase onto the lexicon's classes.
pub fn resolve(phrase: &str) -> Resolution {
    let toks = tokens(phrase);
    let items = items(&toks);
    let mut start = 0;
    let mut attributes = Vec::new();
    let mut last_head = None;
    while start < items.len() {
        // The chunk: items up to the next separator word. An unknown -ed/-ing word
        // after a noun ("the painting placed on the wall") also ends it.
        let mut end = start;
        let mut has_noun = false;
        while end < items.len() {
            let it = &items[end];
            if it.sense.is_none() {
                if SEPARATORS.contains(&it.text.as_str()) {
                    break;
                }
                if has_noun
                    && !ATTRIBUTES.contains(&it.text.as_str())
                    && (it.text.ends_with("ed") || it.text.ends_with("ing"))
                {
                    break;
                }
                if it.text == "that" && has_noun {
                    break;
                }
            }
            if is_noun(it) {
                has_noun = true;
            }
            end += 1;
        }
        let chunk = &items[start..end];
        let head = chunk.iter().rposition(is_noun);
        match head {
            None => {
                // Only function words ("in front", "to the", "brown"): go on.
                attributes.extend(
                    chunk
                        .iter()
                        .filter(|i| ATTRIBUTES.contains(&i.text.as_str()))
                        .map(|i| i.text.clone()),
                );
                start = end + 1;
            }
            Some(h) => {
                let it = &chunk[h];
                let mut attrs: Vec<String> = attributes.clone();
                attrs.extend(
                    chunk[..h]
                        .iter()
                        .filter(|i| !DETERMINERS.contains(&i.text.as_str()))
                        .map(|i| i.text.clone()),
                );
                match it.sense {
                    Some(Sense::Classes(cs)) => {
                        return Resolution::Mapped {
                            head: it.text.clone(),
                            classes: cs.to_vec(),
                            attributes: attrs,
                        };
                    }
                    Some(Sense::Relational) => {
                        let of_follows = items.get(end).is_some_and(|i| i.text == "of");
                        if of_follows {
                            // "bottom of the stairs": about the stairs, at the bottom.
                            attributes = attrs;
                            attributes.push(it.text.clone());
                            last_head = Some(it.text.clone());
                            start = end + 1;
                            continue;
                        }
                        return Resolution::Unmapped {
                            head: Some(it.text.clone()),
                            why: Unmapped::PositionOnly,
                        };
                    }
                    Some(Sense::Room) => {
                        return Resolution::Unmapped {
                            head: Some(it.text.clone()),
                            why: Unmapped::Room,
                        };
                    }
                    Some(Sense::NoClass) => {
                        return Resolution::Unmapped {
                            head: Some(it.text.clone()),
                            why: Unmapped::NoClass,
                        };
                    }
                    None => {
                        return Resolution::Unmapped {
                            head: Some(it.text.clone()),
                            why: Unmapped::Unknown,
                        };
                    }
                }
            }
        }
    }
    match last_head {
        Some(h) => Resolution::Unmapped {
            head: Some(h),
            why: Unmapped::PositionOnly,
        },
        None => Resolution::Unmapped {
            head: None,
            why: Unmapped::NoNoun,
        },
    }
}

/// An item that can head a phrase: a lexicon entry or an unknown content word.
fn is_noun(it: &Item) -> bool {
    match it.sense {
        Some(_) => true,
        None => !is_function_word(&it.text),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn singular_forms() {
        for (w, s) in [
            ("doors", "door"),
            ("stairs", "stair"),
            ("shelves", "shelf"),
            ("couches", "couch"),
            ("benches", "bench"),
            ("cabinets", "cabinet"),
            ("glass", "glass"),
            ("canvas", "canvas"),
            ("pantries", "pantry"),
            ("tvs", "tv"),
            ("sofas", "sofa"),
        ] {
            assert_eq!(singular(w), s, "{w}");
        }
    }

    #[test]
    fn attributes_are_kept_but_do_not_choose_the_class() {
        match resolve("the big wooden door") {
            Resolution::Mapped {
                head,
                classes,
                attributes,
            } => {
                assert_eq!(head, "door");
                assert_eq!(classes, vec!["door"]);
                assert_eq!(attributes, vec!["big".to_string(), "wooden".to_string()]);
            }
            other => panic!("{other:?}"),
        }
        match resolve("bottom of the stairs") {
            Resolution::Mapped {
                classes,
                attributes,
                ..
            } => {
                assert_eq!(classes, vec!["stairs"]);
                assert!(attributes.contains(&"bottom".to_string()));
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn restricting_to_a_model_without_the_class_unmaps() {
        let known = vec!["floor".to_string(), "door".to_string()];
        assert_eq!(
            resolve("the archway").restrict_to(&known).classes(),
            &["door"]
        );
        assert!(matches!(
            resolve("the couch").restrict_to(&known),
            Resolution::Unmapped {
                why: Unmapped::NotInModel,
                ..
            }
        ));
    }
}
