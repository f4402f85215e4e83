//! `--cells`: how a city is split into cells, from a grid spec, a built-in name or a file.
//!
//! - `RxC` (e.g. `2x2`): R × C equal tiles of the network's bounding box, each a site at its
//!   centre, the scenario's RBs split evenly (`CellPlan::grid`).
//! - a built-in name: `city-20x20-4` (2x2) and `city-20x20-16` (4x4), for `city-20x20`.
//! - a TOML file: `[[cell]]` tables with `id`, `x_m`, `y_m`, `rbs` and optionally `roads`
//!   (names); or one `[grid]` table with `rows`, `cols` and optionally `rbs` (the total).
//!
//! The format is documented in docs/CLUSTER.md; every error names the file and what was wrong.

use crate::model::cells::{CellPlan, CellSpec};
use crate::model::Network;
use anyhow::Context;
use serde::Deserialize;
use std::path::Path;

/// Built-in splits: name → (rows, cols).
pub const BUILTIN_CELLS: [(&str, (usize, usize)); 2] =
    [("city-20x20-4", (2, 2)), ("city-20x20-16", (4, 4))];

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CellsFile {
    grid: Option<GridTable>,
    #[serde(default)]
    cell: Vec<CellTable>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct GridTable {
    rows: usize,
    cols: usize,
    /// All cells' RBs together (default: the scenario's `rbs`).
    rbs: Option<usize>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CellTable {
    id: u32,
    x_m: f64,
    y_m: f64,
    rbs: usize,
    #[serde(default)]
    roads: Vec<String>,
}

/// Reads `spec` into a plan of `network`; `rbs` is the scenario's RBs (split by grid specs).
pub fn load_cells(spec: &str, network: &Network, rbs: usize) -> anyhow::Result<CellPlan> {
    if let Some((r, c)) = parse_grid(spec) {
        return CellPlan::grid(network, r, c, rbs).with_context(|| format!("--cells {spec}"));
    }
    if let Some((_, (r, c))) = BUILTIN_CELLS.iter().find(|(n, _)| *n == spec) {
        return CellPlan::grid(network, *r, *c, rbs).with_context(|| format!("--cells {spec}"));
    }
    let path = Path::new(spec);
    if !path.exists() {
        anyhow::bail!(
            "--cells {spec:?}: not RxC (e.g. 2x2), not a built-in ({}), and no such file",
            BUILTIN_CELLS.map(|(n, _)| n).join(", ")
        );
    }
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {spec}"))?;
    parse_cells(&text, network, rbs).with_context(|| format!("cells file {spec}"))
}

/// Parses a cells file's text.
pub fn parse_cells(text: &str, network: &Network, rbs: usize) -> anyhow::Result<CellPlan> {
    let f: CellsFile = toml::from_str(text)?;
    match (f.grid, f.cell.is_empty()) {
        (Some(g), true) => Ok(CellPlan::grid(
            network,
            g.rows,
            g.cols,
            g.rbs.unwrap_or(rbs),
        )?),
        (None, false) => Ok(CellPlan::new(
            network,
            f.cell
                .into_iter()
                .map(|c| CellSpec {
                    id: c.id,
                    x_m: c.x_m,
                    y_m: c.y_m,
                    rbs: c.rbs,
                    roads: c.roads,
                })
                .collect(),
        )?),
        (Some(_), false) => anyhow::bail!("give either [grid] or [[cell]] tables, not both"),
        (None, true) => anyhow::bail!("no [grid] table and no [[cell]] tables"),
    }
}

/// `RxC` → (R, C).
fn parse_grid(spec: &str) -> Option<(usize, usize)> {
    let (r, c) = spec.split_once(['x', 'X'])?;
    Some((r.trim().parse().ok()?, c.trim().parse().ok()?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::GridSpec;

    fn net() -> Network {
        Network::grid(GridSpec::default()).unwrap()
    }

    #[test]
    fn a_grid_spec_a_builtin_and_a_file_all_give_plans() {
        assert_eq!(load_cells("2x2", &net(), 40).unwrap().len(), 4);
        let city = Network::grid(GridSpec {
            rows: 20,
            cols: 20,
            ..GridSpec::default()
        })
        .unwrap();
        let p = load_cells("city-20x20-16", &city, 2500).unwrap();
        assert_eq!(p.len(), 16);
        let roads = p.road_counts();
        assert_eq!(roads.iter().sum::<usize>(), 760);
        // docs/CLUSTER.md quotes these.
        assert_eq!(
            (roads.iter().min(), roads.iter().max()),
            (Some(&40), Some(&50))
        );
        let rbs: Vec<usize> = p.cells().iter().map(|c| c.rbs).collect();
        assert_eq!((rbs[0], rbs[15]), (157, 156));
        let q = load_cells("city-20x20-4", &city, 2500)
            .unwrap()
            .road_counts();
        assert_eq!(
            q,
            vec![200, 190, 190, 180],
            "ties on the middle lines go to the lower id"
        );
        let p = parse_cells("[grid]\nrows = 1\ncols = 2\nrbs = 6\n", &net(), 40).unwrap();
        assert_eq!(
            p.cells().iter().map(|c| c.rbs).collect::<Vec<_>>(),
            vec![3, 3]
        );
        let text = "[[cell]]\nid = 0\nx_m = 0\ny_m = 0\nrbs = 5\n\n[[cell]]\nid = 1\nx_m = 1300\ny_m = 750\nrbs = 7\n";
        let p = parse_cells(text, &net(), 40).unwrap();
        assert_eq!(p.cell(1).unwrap().rbs, 7);
    }

    #[test]
    fn a_bad_cells_spec_says_what_is_wrong() {
        let e = load_cells("nowhere.toml", &net(), 40)
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a built-in"), "{e}");
        let e = format!(
            "{:#}",
            parse_cells("[grid]\nrows = 1\ncols = 2\nsize = 3\n", &net(), 40).unwrap_err()
        );
        assert!(e.contains("size"), "{e}");
        let e = format!("{:#}", parse_cells("", &net(), 40).unwrap_err());
        assert!(e.contains("no [grid]"), "{e}");
        let e = format!(
            "{:#}",
            parse_cells(
                "[[cell]]\nid = 0\nx_m = 0\ny_m = 0\nrbs = 1\nroads = [\"zz\"]\n",
                &net(),
                40
            )
            .unwrap_err()
        );
        assert!(e.contains("\"zz\""), "{e}");
    }
}
