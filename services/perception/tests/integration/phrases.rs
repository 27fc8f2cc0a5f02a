//! The phrase lexicon against a table of phrases and the classes they must map to
//! (or "unmapped"). The `r2r` rows are noun phrases copied from the real R2R-CE
//! instructions in data/r2r-ce/ (vendored); the test checks that each one really
//! occurs there.

use navi_perception::lexicon::{Resolution, resolve};

const TABLES: &[&str] = &["dining_table", "coffee_table", "desk"];
const U: &[&str] = &[];

/// (phrase, expected classes (empty = unmapped), taken from the R2R instructions)
const TABLE: &[(&str, &[&str], bool)] = &[
    // the examples
    ("wooden door", &["door"], false),
    ("the wooden door", &["door"], false),
    ("the couch", &["sofa"], false),
    ("kitchen counter", &["counter"], false),
    ("green plant", &["plant"], false),
    ("archway", &["door"], false),
    ("doorway", &["door"], false),
    ("entrance", &["door"], false),
    ("bottom of the stairs", &["stairs"], false),
    ("staircase", &["stairs"], false),
    ("steps", &["stairs"], false),
    ("television", &["tv"], false),
    ("bed room", U, false),
    ("the table with the lamp", TABLES, false),
    // synonyms, plurals, determiners, attributes, compounds
    ("a large black leather sofa", &["sofa"], false),
    ("those two armchairs", &["armchair"], false),
    ("the TV", &["tv"], false),
    ("T.V.", &["tv"], false),
    ("fridge", &["fridge"], false),
    ("the stainless steel refrigerator", &["fridge"], false),
    ("washing-machine", &["washing_machine"], false),
    ("the washer and dryer", &["washing_machine"], false),
    ("bookcase", &["bookshelf"], false),
    ("the wall shelves", &["shelf"], false),
    ("kitchen cupboards", &["cabinet"], false),
    ("chest of drawers", &["cabinet"], false),
    (
        "the coffee table in front of the sofa",
        &["coffee_table"],
        false,
    ),
    ("a dining table", &["dining_table"], false),
    ("the desk by the window", &["desk"], false),
    ("wall clock", &["clock"], false),
    ("floor lamp", &["lamp"], false),
    ("the grey carpet", &["rug"], false),
    ("potted plants", &["plant"], false),
    ("the toilet", &["toilet"], false),
    ("the bath tub", &["bathtub"], false),
    ("the white ceiling", &["ceiling"], false),
    ("the tiled floor", &["floor"], false),
    ("the blue wall", &["wall"], false),
    ("in front of the door", &["door"], false),
    ("next to the sink", &["sink"], false),
    ("the top of the staircase", &["stairs"], false),
    ("the foot of the bed", &["bed"], false),
    ("the living room door", &["door"], false),
    ("the kitchen sink", &["sink"], false),
    ("the entrance to the dining room", &["door"], false),
    ("the wardrobe", &["wardrobe"], false),
    ("the painting above the fireplace", &["painting"], false),
    ("the framed pictures", &["painting"], false),
    // rooms, things without a class, positions, nonsense: unmapped
    ("the kitchen", U, false),
    ("the living room", U, false),
    ("the entrance hall", U, false),
    ("bathroom", U, false),
    ("the window", U, false),
    ("the pool table", U, false),
    ("the bedside table", U, false),
    ("the door handle", U, false),
    ("the corner", U, false),
    ("the left", U, false),
    ("the end of the hallway", U, false),
    ("the", U, false),
    ("white", U, false),
    ("flibbertigibbet", U, false),
    // noun phrases from the real R2R-CE instructions
    ("the archway", &["door"], true),
    ("the dining table", &["dining_table"], true),
    ("the counters", &["counter"], true),
    ("stove", &["stove"], true),
    ("oven", &["stove"], true),
    ("the sink", &["sink"], true),
    ("the corner of the bed", &["bed"], true),
    ("the large clock", &["clock"], true),
    ("the thermostat on the wall", U, true),
    ("the door before the bedroom", &["door"], true),
    ("the tub and sink", &["bathtub"], true),
    ("the dining room table", &["dining_table"], true),
    ("the doorway by the flower pot", &["door"], true),
    ("the staircase", &["stairs"], true),
    ("the lamp", &["lamp"], true),
    ("the front door", &["door"], true),
    ("bed lamp", &["lamp"], true),
    ("some plants", &["plant"], true),
    ("some lounge chairs", &["chair"], true),
    ("the large tub", &["bathtub"], true),
    ("the treadmill", U, true),
    ("the fireplace", U, true),
    ("the next set of doors", &["door"], true),
    ("the sculpture", U, true),
    ("the white double doors", &["door"], true),
    ("the white rug in the hallway", &["rug"], true),
    ("hall table", TABLES, true),
    ("table clock", &["clock"], true),
    ("bathroom door threshold", &["door"], true),
    ("the table under the mirror", TABLES, true),
    ("the open arched door", &["door"], true),
    ("spider plant", &["plant"], true),
    ("short flight of stairs", &["stairs"], true),
    ("the console table", TABLES, true),
    ("the banister to the stairs", U, true),
    ("the island", &["counter"], true),
    ("the end table next to the couch", &["coffee_table"], true),
    ("the bookshelf", &["bookshelf"], true),
    ("the bathtub", &["bathtub"], true),
    ("the red carpet", &["rug"], true),
    ("the floor cabinets", &["cabinet"], true),
    ("doll hutch", &["cabinet"], true),
    ("a wooden cabinet", &["cabinet"], true),
    ("the glass info panes", U, true),
    ("the first few steps of the stairs", &["stairs"], true),
    ("the two white sofas", &["sofa"], true),
    (
        "the closed brown and frosted glass french doors",
        &["door"],
        true,
    ),
    ("the sofa end table", &["coffee_table"], true),
    ("sisal carpet runner", &["rug"], true),
    ("open white door", &["door"], true),
    ("the painting placed on the wall", &["painting"], true),
    ("the mirror sliding closet doors", &["door"], true),
    ("the leftmost door", &["door"], true),
    ("the large painting", &["painting"], true),
    ("the red bed", &["bed"], true),
    ("the tile floor", &["floor"], true),
    ("the railing", U, true),
    ("the chandelier", U, true),
    ("the billiards table", U, true),
    ("the white couch", &["sofa"], true),
    ("the second sink", &["sink"], true),
    ("a white vase", U, true),
    ("the side of the bed", &["bed"], true),
    ("the fire extinguisher", U, true),
    ("pictures and table", &["painting"], true),
    ("piano", U, true),
    ("the sliding doors", &["door"], true),
    ("the dinning room table", &["dining_table"], true),
    ("the glass doors", &["door"], true),
    ("the pool table", U, true),
    ("the chair", &["chair"], true),
    ("the rug in front of the animal head", &["rug"], true),
    ("the dresser drawers", &["cabinet"], true),
    ("the laundry room", U, true),
    ("the microwave", U, true),
    ("refrigerator", &["fridge"], true),
    ("barstools", &["chair"], true),
    ("four person table", TABLES, true),
    ("the wine room", U, true),
    ("the TV room", U, true),
    ("the kitchen entrance", &["door"], true),
    ("the table and chairs", TABLES, true),
    ("the entrance of the bedroom", &["door"], true),
    ("the stairs", &["stairs"], true),
    ("the hallway", U, true),
    ("the exercise room", U, true),
    ("the rightmost doorway", &["door"], true),
    ("top of stair landing", U, true),
    ("a frame on the wall", U, true),
];

fn instructions() -> String {
    let path = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/r2r-ce/OpenNav_R2R-CE_100_v1-2_val_unseen.json.gz");
    let file = navi_episodes::format::read_episodes(&path)
        .unwrap_or_else(|e| panic!("the real R2R-CE episodes at {}: {e}", path.display()));
    file.episodes
        .iter()
        .map(|e| e.instruction.instruction_text.to_lowercase())
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn phrase_table() {
    let text = instructions();
    let mut failures = Vec::new();
    let mut from_r2r = 0;
    for (phrase, want, r2r) in TABLE {
        if *r2r {
            from_r2r += 1;
            assert!(
                text.contains(&phrase.to_lowercase()),
                "{phrase:?} is marked as taken from the R2R instructions but is not in them"
            );
        }
        let got = resolve(phrase);
        let classes: Vec<&str> = got.classes().to_vec();
        if classes != *want {
            failures.push(format!("{phrase:?}: expected {want:?}, got {got:?}"));
        }
        if want.is_empty() {
            assert!(matches!(got, Resolution::Unmapped { .. }), "{phrase:?}");
        }
    }
    assert!(
        TABLE.len() >= 100 && from_r2r >= 60,
        "{} rows, {from_r2r} from R2R",
        TABLE.len()
    );
    assert!(
        failures.is_empty(),
        "{} of {} phrases wrong:\n{}",
        failures.len(),
        TABLE.len(),
        failures.join("\n")
    );
}

#[test]
fn every_lexicon_class_is_a_simulator_label() {
    let labels: Vec<&str> = (0..30u8).map(navi_world::label_name).collect();
    for (phrase, want, _) in TABLE {
        for c in *want {
            assert!(labels.contains(c), "{phrase:?} -> {c} is not a label");
        }
    }
}
