//! Semantic classes of the per-pixel label buffer and object categories.

/// Label of pixels where nothing was drawn.
pub const LABEL_VOID: u8 = 0;
pub const LABEL_FLOOR: u8 = 1;
pub const LABEL_WALL: u8 = 2;
pub const LABEL_CEILING: u8 = 3;
/// Door leaves, door frames and the jambs/lintels of doorways and archways.
pub const LABEL_DOOR: u8 = 4;
/// First object category label; `Category as u8 + LABEL_OBJECT_BASE`.
pub const LABEL_OBJECT_BASE: u8 = 5;

/// Object categories of the simulator, spelled as in instructions/labels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Category {
    Bed,
    Sofa,
    Armchair,
    DiningTable,
    Chair,
    Counter,
    Fridge,
    Stove,
    Sink,
    Toilet,
    Bathtub,
    Bookshelf,
    Desk,
    Plant,
    Tv,
    Painting,
    Lamp,
    Rug,
    Wardrobe,
    WashingMachine,
    Clock,
    Stairs,
    CoffeeTable,
    Shelf,
    Cabinet,
}

/// All categories in label order.
pub const CATEGORIES: [Category; 25] = [
    Category::Bed,
    Category::Sofa,
    Category::Armchair,
    Category::DiningTable,
    Category::Chair,
    Category::Counter,
    Category::Fridge,
    Category::Stove,
    Category::Sink,
    Category::Toilet,
    Category::Bathtub,
    Category::Bookshelf,
    Category::Desk,
    Category::Plant,
    Category::Tv,
    Category::Painting,
    Category::Lamp,
    Category::Rug,
    Category::Wardrobe,
    Category::WashingMachine,
    Category::Clock,
    Category::Stairs,
    Category::CoffeeTable,
    Category::Shelf,
    Category::Cabinet,
];

/// Number of distinct labels (void, floor, wall, ceiling, door, categories).
pub const NUM_LABELS: usize = LABEL_OBJECT_BASE as usize + CATEGORIES.len();

impl Category {
    /// Name as the label set spells it, e.g. "dining_table".
    pub fn name(self) -> &'static str {
        match self {
            Category::Bed => "bed",
            Category::Sofa => "sofa",
            Category::Armchair => "armchair",
            Category::DiningTable => "dining_table",
            Category::Chair => "chair",
            Category::Counter => "counter",
            Category::Fridge => "fridge",
            Category::Stove => "stove",
            Category::Sink => "sink",
            Category::Toilet => "toilet",
            Category::Bathtub => "bathtub",
            Category::Bookshelf => "bookshelf",
            Category::Desk => "desk",
            Category::Plant => "plant",
            Category::Tv => "tv",
            Category::Painting => "painting",
            Category::Lamp => "lamp",
            Category::Rug => "rug",
            Category::Wardrobe => "wardrobe",
            Category::WashingMachine => "washing_machine",
            Category::Clock => "clock",
            Category::Stairs => "stairs",
            Category::CoffeeTable => "coffee_table",
            Category::Shelf => "shelf",
            Category::Cabinet => "cabinet",
        }
    }

    /// Label value in the semantic buffer.
    pub fn label(self) -> u8 {
        LABEL_OBJECT_BASE + self as u8
    }

    /// Whether the object blocks walking (rugs, paintings and clocks do not).
    pub fn is_obstacle(self) -> bool {
        !matches!(self, Category::Rug | Category::Painting | Category::Clock)
    }
}

/// Name of a label value ("void", "floor", "wall", "ceiling", "door", or a category).
pub fn label_name(label: u8) -> &'static str {
    match label {
        LABEL_VOID => "void",
        LABEL_FLOOR => "floor",
        LABEL_WALL => "wall",
        LABEL_CEILING => "ceiling",
        LABEL_DOOR => "door",
        l => CATEGORIES
            .get((l - LABEL_OBJECT_BASE) as usize)
            .map(|c| c.name())
            .unwrap_or("unknown"),
    }
}
