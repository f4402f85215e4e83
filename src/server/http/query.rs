//! Query strings and path parameters, parsed strictly: an unknown parameter, a repeated one,
//! or a value out of range is a 400 naming it. A leaf over [`super::problem`].

use super::problem::Problem;
use axum::extract::rejection::PathRejection;
use axum::extract::Path;

/// Default and largest `page_size`.
pub const DEFAULT_PAGE_SIZE: usize = 100;
pub const MAX_PAGE_SIZE: usize = 1000;

/// Decodes `%XX` and `+` in one query component.
fn decode_component(raw: &str, what: &str) -> Result<String, Problem> {
    let bytes = raw.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            b'+' => out.push(b' '),
            b'%' => {
                let hex = bytes
                    .get(i + 1..i + 3)
                    .and_then(|h| std::str::from_utf8(h).ok())
                    .and_then(|h| u8::from_str_radix(h, 16).ok())
                    .ok_or_else(|| {
                        Problem::invalid(what, format!("bad percent-encoding in {what:?}"))
                    })?;
                out.push(hex);
                i += 2;
            }
            b => out.push(b),
        }
        i += 1;
    }
    String::from_utf8(out)
        .map_err(|_| Problem::invalid(what, format!("{what:?} is not valid UTF-8")))
}

/// A parsed query string: each allowed parameter at most once, nothing else.
pub(super) struct Query(Vec<(String, String)>);

impl Query {
    pub(super) fn parse(raw: Option<&str>, allowed: &[&str]) -> Result<Query, Problem> {
        let mut out: Vec<(String, String)> = Vec::new();
        for pair in raw.unwrap_or("").split('&').filter(|p| !p.is_empty()) {
            let (k, v) = pair.split_once('=').unwrap_or((pair, ""));
            let k = decode_component(k, "query")?;
            if k.is_empty() {
                return Err(Problem::invalid(
                    "query",
                    format!("{pair:?} has no parameter name"),
                ));
            }
            let v = decode_component(v, &k)?;
            if !allowed.contains(&k.as_str()) {
                let known = if allowed.is_empty() {
                    "this endpoint takes no parameters".to_owned()
                } else {
                    format!("allowed: {}", allowed.join(", "))
                };
                return Err(Problem::invalid(
                    &k,
                    format!("unknown parameter {k:?} ({known})"),
                ));
            }
            if out.iter().any(|(o, _)| *o == k) {
                return Err(Problem::invalid(&k, format!("parameter {k:?} given twice")));
            }
            out.push((k, v));
        }
        Ok(Query(out))
    }

    pub(super) fn get(&self, k: &str) -> Option<&str> {
        self.0.iter().find(|(o, _)| o == k).map(|(_, v)| v.as_str())
    }

    pub(super) fn page_size(&self) -> Result<usize, Problem> {
        let Some(v) = self.get("page_size") else {
            return Ok(DEFAULT_PAGE_SIZE);
        };
        match v.parse::<usize>() {
            Ok(n) if (1..=MAX_PAGE_SIZE).contains(&n) => Ok(n),
            _ => Err(Problem::invalid(
                "page_size",
                format!("`page_size` must be an integer from 1 to {MAX_PAGE_SIZE}, got {v:?}"),
            )),
        }
    }

    pub(super) fn millis(&self, k: &str) -> Result<Option<i64>, Problem> {
        self.get(k)
            .map(|v| {
                v.parse::<i64>().map_err(|_| {
                    Problem::invalid(
                        k,
                        format!("`{k}` must be an integer (ms since the Unix epoch), got {v:?}"),
                    )
                })
            })
            .transpose()
    }
}

/// Vehicle page tokens: `v1.` and the hex of the last id of the page (opaque to clients).
pub(super) fn vehicle_token(last_id: &str) -> String {
    let mut s = String::with_capacity(3 + 2 * last_id.len());
    s.push_str("v1.");
    for b in last_id.bytes() {
        s.push_str(&format!("{b:02x}"));
    }
    s
}

pub(super) fn parse_vehicle_token(token: &str) -> Result<String, Problem> {
    let bad = || {
        Problem::invalid(
            "page_token",
            "`page_token` is not a token this endpoint gave out",
        )
    };
    let hex = token.strip_prefix("v1.").ok_or_else(bad)?;
    if hex.is_empty() || hex.len() % 2 != 0 || hex.len() > 2 * 128 {
        return Err(bad());
    }
    let bytes = (0..hex.len())
        .step_by(2)
        .map(|i| {
            hex.get(i..i + 2)
                .and_then(|h| u8::from_str_radix(h, 16).ok())
        })
        .collect::<Option<Vec<u8>>>()
        .ok_or_else(bad)?;
    String::from_utf8(bytes).map_err(|_| bad())
}

pub(super) fn path_param(p: Result<Path<String>, PathRejection>) -> Result<String, Problem> {
    p.map(|Path(s)| s)
        .map_err(|e| Problem::invalid("id", format!("bad path parameter: {}", e.body_text())))
}

/// The filters of `/trips` and `/decisions`, validated.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(super) struct HistoryQuery {
    pub vehicle_id: Option<String>,
    pub since_ms: Option<i64>,
    pub until_ms: Option<i64>,
    pub page_size: usize,
    pub page_token: Option<String>,
}

const HISTORY_PARAMS: [&str; 5] = [
    "vehicle_id",
    "since_ms",
    "until_ms",
    "page_size",
    "page_token",
];

pub(super) fn history_query(raw: Option<&str>) -> Result<HistoryQuery, Problem> {
    let q = Query::parse(raw, &HISTORY_PARAMS)?;
    let vehicle_id = match q.get("vehicle_id") {
        Some(v) => Some(
            crate::api::convert::vehicle_id("vehicle_id", v)
                .map_err(|e| Problem::invalid("vehicle_id", e.to_string()))?
                .to_owned(),
        ),
        None => None,
    };
    let since_ms = q.millis("since_ms")?;
    let until_ms = q.millis("until_ms")?;
    if let (Some(s), Some(u)) = (since_ms, until_ms) {
        if u <= s {
            return Err(Problem::invalid(
                "until_ms",
                format!("`until_ms` ({u}) is not after `since_ms` ({s})"),
            ));
        }
    }
    let page_token = match q.get("page_token") {
        Some("") => {
            return Err(Problem::invalid(
                "page_token",
                "`page_token` is empty (omit it for the first page)",
            ))
        }
        Some(t) if t.len() > 512 => {
            return Err(Problem::invalid(
                "page_token",
                "`page_token` is not a token this endpoint gave out",
            ))
        }
        t => t.map(str::to_owned),
    };
    Ok(HistoryQuery {
        vehicle_id,
        since_ms,
        until_ms,
        page_size: q.page_size()?,
        page_token,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vehicle_tokens_round_trip_and_junk_is_refused() {
        for id in ["a", "car-1", "ü-☃", &"x".repeat(128)] {
            assert_eq!(
                parse_vehicle_token(&vehicle_token(id)).ok().as_deref(),
                Some(id)
            );
        }
        for bad in ["", "v1.", "v1.zz", "v1.6", "v2.61", "61", "v1.ff"] {
            let p = parse_vehicle_token(bad).unwrap_err();
            assert_eq!((p.status, p.field.as_deref()), (400, Some("page_token")));
        }
    }

    #[test]
    fn queries_are_strict() {
        let q = Query::parse(
            Some("page_size=5&page_token=v1.61"),
            &["page_size", "page_token"],
        )
        .unwrap();
        assert_eq!(q.page_size().unwrap(), 5);
        assert_eq!(q.get("page_token"), Some("v1.61"));
        let p = Query::parse(Some("pagesize=5"), &["page_size"])
            .err()
            .unwrap();
        assert_eq!(p.field.as_deref(), Some("pagesize"));
        let p = Query::parse(Some("page_size=1&page_size=2"), &["page_size"])
            .err()
            .unwrap();
        assert_eq!(p.field.as_deref(), Some("page_size"));
        for bad in ["0", "1001", "-1", "ten", ""] {
            let q = Query::parse(Some(&format!("page_size={bad}")), &["page_size"]).unwrap();
            assert_eq!(
                q.page_size().unwrap_err().field.as_deref(),
                Some("page_size")
            );
        }
        let q = Query::parse(Some("vehicle_id=car%2D1+x"), &["vehicle_id"]).unwrap();
        assert_eq!(q.get("vehicle_id"), Some("car-1 x"));
        assert!(Query::parse(Some("vehicle_id=%zz"), &["vehicle_id"]).is_err());
        let h = history_query(Some("since_ms=10&until_ms=5")).unwrap_err();
        assert_eq!(h.field.as_deref(), Some("until_ms"));
        let h = history_query(Some("since_ms=soon")).unwrap_err();
        assert_eq!(h.field.as_deref(), Some("since_ms"));
    }
}

/// Property tests (issue #23 §3): arbitrary query strings and page tokens parse or are a 400
/// naming the parameter, never a panic; every vehicle id round-trips through its token.
/// The fuzz target `rest_query` (fuzz/) sends the same through the router.
#[cfg(test)]
mod proptests {
    use super::*;
    use proptest::prelude::*;

    /// Query text: mostly the parser's own alphabet (`&`, `=`, `%XX`, `+`), sometimes anything.
    fn raw_query() -> impl Strategy<Value = String> {
        prop_oneof![
            "((page_size|page_token|vehicle_id|since_ms|until_ms|x)(=[-a-zA-Z0-9%+.]{0,8})?&?){0,5}",
            "[a-z_=&%+0-9A-F]{0,40}",
            any::<String>(),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 1024, ..ProptestConfig::default() })]

        #[test]
        fn any_query_string_parses_or_is_a_400_naming_a_parameter(raw in raw_query()) {
            match Query::parse(Some(&raw), &HISTORY_PARAMS) {
                Ok(q) => {
                    for (k, _) in &q.0 {
                        prop_assert!(HISTORY_PARAMS.contains(&k.as_str()));
                        prop_assert_eq!(q.0.iter().filter(|(o, _)| o == k).count(), 1);
                    }
                }
                Err(p) => {
                    prop_assert_eq!(p.status, 400);
                    prop_assert!(p.field.is_some(), "{:?}", p);
                }
            }
            match history_query(Some(&raw)) {
                Ok(h) => {
                    prop_assert!((1..=MAX_PAGE_SIZE).contains(&h.page_size));
                    if let (Some(s), Some(u)) = (h.since_ms, h.until_ms) {
                        prop_assert!(u > s);
                    }
                    prop_assert!(h.page_token.as_ref().is_none_or(|t| !t.is_empty() && t.len() <= 512));
                }
                // The field is the parameter as sent (`=1`, with no name: `query`).
                Err(p) => {
                    prop_assert_eq!(p.status, 400);
                    prop_assert!(p.field.as_deref().is_some_and(|f| !f.is_empty()), "{:?}", p);
                }
            }
        }

        #[test]
        fn a_page_size_is_accepted_exactly_from_1_to_the_maximum(n in any::<i64>()) {
            let q = Query::parse(Some(&format!("page_size={n}")), &["page_size"]).expect("parses");
            match q.page_size() {
                Ok(size) => prop_assert_eq!(i64::try_from(size).ok(), Some(n)),
                Err(p) => {
                    prop_assert!(!(1..=MAX_PAGE_SIZE as i64).contains(&n));
                    prop_assert_eq!(p.field.as_deref(), Some("page_size"));
                }
            }
        }

        #[test]
        fn every_vehicle_id_round_trips_through_its_page_token(
            id in prop_oneof!["\\PC{1,32}", "[ -~]{1,128}"],
        ) {
            prop_assert_eq!(parse_vehicle_token(&vehicle_token(&id)).ok(), Some(id));
        }

        #[test]
        fn any_page_token_is_refused_naming_it_or_is_one_this_endpoint_could_give_out(
            t in prop_oneof!["v1\\.[0-9a-fA-F]{0,300}", "v1\\..{0,20}", any::<String>()],
        ) {
            match parse_vehicle_token(&t) {
                Ok(id) => {
                    prop_assert!(!id.is_empty() && id.len() <= 128);
                    prop_assert_eq!(vehicle_token(&id), t.to_ascii_lowercase());
                }
                Err(p) => prop_assert_eq!((p.status, p.field.as_deref()), (400, Some("page_token"))),
            }
        }
    }
}
