//! Episode seed lists as the CLI writes them: `A..B` (inclusive) or `a,b,c`.

use std::fmt;

/// A non-empty list of episode seeds.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Seeds(pub Vec<u64>);

/// Parses `A..B` (inclusive) or `a,b,c`.
pub fn parse_seeds(s: &str) -> Result<Seeds, String> {
    let err = || format!("{s:?}: expected seeds as A..B or a,b,c");
    let v: Vec<u64> = if let Some((a, b)) = s.split_once("..") {
        let (a, b): (u64, u64) = (
            a.trim().parse().map_err(|_| err())?,
            b.trim().parse().map_err(|_| err())?,
        );
        if b < a || b - a >= 100_000 {
            return Err(format!("{s:?}: need A <= B and at most 100000 seeds"));
        }
        (a..=b).collect()
    } else {
        s.split(',')
            .map(|x| x.trim().parse().map_err(|_| err()))
            .collect::<Result<_, _>>()?
    };
    if v.is_empty() {
        return Err(err());
    }
    Ok(Seeds(v))
}

/// The CLI form back: `A..B` for a run of consecutive seeds, else `a,b,c`.
pub fn seeds_spec(v: &[u64]) -> String {
    let consecutive = v.len() > 1 && v.windows(2).all(|w| w[1] == w[0].wrapping_add(1));
    if consecutive {
        format!("{}..{}", v[0], v[v.len() - 1])
    } else {
        v.iter().map(u64::to_string).collect::<Vec<_>>().join(",")
    }
}

impl fmt::Display for Seeds {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&seeds_spec(&self.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seed_lists_print_back_in_the_form_they_parse_from() {
        for s in ["1..20", "5001..5005", "3,1,2", "3,5", "7"] {
            assert_eq!(parse_seeds(s).unwrap().to_string(), s);
        }
        assert_eq!(parse_seeds("4, 5 ,6").unwrap().to_string(), "4..6");
    }

    #[test]
    fn malformed_seed_lists_are_refused_with_the_input_named() {
        for s in ["", "a..b", "5..1", "1,,2", "0..100000"] {
            let e = parse_seeds(s).unwrap_err();
            assert!(e.contains(&format!("{s:?}")), "{e}");
        }
    }
}
