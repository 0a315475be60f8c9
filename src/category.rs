//! Object categories synth knows by name.
//!
//! A category names a family of objects (chairs, tables, ...): the built-in procedural
//! generators are keyed by it, scene presets select it, and annotations record it.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// An object category.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Category {
    /// Chairs: arm chairs, side chairs, office chairs, stools with backs.
    Chair,
    /// Tables: dining, coffee and side tables.
    Table,
    /// Sofas of one to four seats.
    Sofa,
    /// Beds, with or without head- and footboards.
    Bed,
    /// Passenger cars: sedans, hatchbacks, SUVs, vans.
    Car,
}

impl Category {
    /// Every category, in a fixed order.
    pub const ALL: [Category; 5] = [
        Category::Chair,
        Category::Table,
        Category::Sofa,
        Category::Bed,
        Category::Car,
    ];

    /// The lowercase name used on the command line, in scene files and in annotations.
    pub fn name(self) -> &'static str {
        match self {
            Category::Chair => "chair",
            Category::Table => "table",
            Category::Sofa => "sofa",
            Category::Bed => "bed",
            Category::Car => "car",
        }
    }

    /// A stable 1-based id, used where external formats want integer category ids.
    pub fn id(self) -> u32 {
        match self {
            Category::Chair => 1,
            Category::Table => 2,
            Category::Sofa => 3,
            Category::Bed => 4,
            Category::Car => 5,
        }
    }
}

impl fmt::Display for Category {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The error for a category name synth does not know.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown category '{name}' (known: chair, table, sofa, bed, car)")]
pub struct UnknownCategory {
    /// The name that was given.
    pub name: String,
}

/// Parses a category name in any letter case (`chair`, `Chair`, `CHAIR`).
impl FromStr for Category {
    type Err = UnknownCategory;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Category::ALL
            .into_iter()
            .find(|c| c.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| UnknownCategory {
                name: crate::message::quote(s).into_owned(),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for c in Category::ALL {
            assert_eq!(c.name().parse::<Category>(), Ok(c));
        }
        assert!("lamp".parse::<Category>().is_err());
    }

    #[test]
    fn names_parse_in_any_case() {
        assert_eq!("Chair".parse::<Category>(), Ok(Category::Chair));
        assert_eq!("SOFA".parse::<Category>(), Ok(Category::Sofa));
        assert!("chairs".parse::<Category>().is_err());
        let long = "x".repeat(100_000);
        let err = long.parse::<Category>().expect_err("unknown");
        assert!(err.to_string().len() < 400, "the name is quoted capped");
    }
}
