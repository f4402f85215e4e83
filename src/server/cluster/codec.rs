//! The wire form of one cell's road estimates for one slot, as other cells read them.
//!
//! Each slot a cell puts one batch — every link it serves — under its key in the estimates
//! bucket (`cluster::bucket`), not one message per road. The batch is a small fixed-layout
//! binary record (little endian), so a 16-cell city's traffic is arithmetic, not guesswork
//! (docs/CLUSTER.md):
//!
//! ```text
//! magic "AGE1" | cell u32 | slot u64 | published_unix_ms i64 | count u32
//! count × ( link u32 | flow f32 | capacity f32 | travel_time_s f32 | travel_time_std_s f32
//!           | aoi_sum_slots f32 | mean_aoi_s f32 )
//! ```
//!
//! 28 bytes per link plus a 28-byte header. What comes off the bus is untrusted input: a
//! batch that is short, long, of another version, or carries a non-finite or negative figure
//! or a link the network lacks is refused whole with the reason ([`DecodeError`]).

use crate::model::{LinkEstimate, LinkId};
use thiserror::Error;

const MAGIC: &[u8; 4] = b"AGE1";
const HEADER: usize = 28;
const ROW: usize = 28;

/// One cell's estimates of its own links at one slot.
#[derive(Clone, Debug, PartialEq)]
pub struct EstimateBatch {
    pub cell: u32,
    pub slot: u64,
    /// Wall-clock time it was published (ms since the Unix epoch): its age in a reader is
    /// the reader's clock minus this.
    pub published_unix_ms: i64,
    pub links: Vec<(LinkId, LinkEstimate)>,
}

/// Why a batch read off the bus was refused.
#[derive(Debug, Error, PartialEq)]
pub enum DecodeError {
    #[error("estimate batch of {0} bytes is shorter than its 28-byte header")]
    Short(usize),
    #[error("estimate batch does not start with \"AGE1\" (another version or not a batch)")]
    Magic,
    #[error("estimate batch says {count} links but holds {bytes} bytes after its header")]
    Length { count: u32, bytes: usize },
    #[error("estimate batch names link {link}, but the network has {links}")]
    UnknownLink { link: u32, links: usize },
    #[error("estimate batch: link {link} has a negative or non-finite {field}")]
    BadFigure { link: u32, field: &'static str },
}

impl EstimateBatch {
    /// The batch's bytes.
    pub fn encode(&self) -> Vec<u8> {
        let mut b = Vec::with_capacity(HEADER + ROW * self.links.len());
        b.extend_from_slice(MAGIC);
        b.extend_from_slice(&self.cell.to_le_bytes());
        b.extend_from_slice(&self.slot.to_le_bytes());
        b.extend_from_slice(&self.published_unix_ms.to_le_bytes());
        b.extend_from_slice(&(self.links.len() as u32).to_le_bytes());
        for (l, e) in &self.links {
            b.extend_from_slice(&l.0.to_le_bytes());
            for x in [
                e.flow,
                e.capacity,
                e.travel_time_s,
                e.travel_time_std_s,
                e.aoi_sum_slots,
                e.mean_aoi_s,
            ] {
                b.extend_from_slice(&(x as f32).to_le_bytes());
            }
        }
        b
    }

    /// Reads a batch, checking every figure against a network of `num_links` links.
    pub fn decode(bytes: &[u8], num_links: usize) -> Result<Self, DecodeError> {
        if bytes.len() < HEADER {
            return Err(DecodeError::Short(bytes.len()));
        }
        if &bytes[..4] != MAGIC {
            return Err(DecodeError::Magic);
        }
        let u32_at =
            |i: usize| u32::from_le_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
        let u64_at = |i: usize| {
            let mut a = [0u8; 8];
            a.copy_from_slice(&bytes[i..i + 8]);
            u64::from_le_bytes(a)
        };
        let count = u32_at(24);
        let body = bytes.len() - HEADER;
        if body != count as usize * ROW {
            return Err(DecodeError::Length { count, bytes: body });
        }
        let f32_at = |i: usize| f32::from_bits(u32_at(i)) as f64;
        let mut links = Vec::with_capacity(count as usize);
        for k in 0..count as usize {
            let at = HEADER + k * ROW;
            let link = u32_at(at);
            if link as usize >= num_links {
                return Err(DecodeError::UnknownLink {
                    link,
                    links: num_links,
                });
            }
            let mut f = [0.0; 6];
            for (j, name) in FIELDS.iter().enumerate() {
                let x = f32_at(at + 4 + 4 * j);
                if !(x.is_finite() && x >= 0.0) {
                    return Err(DecodeError::BadFigure { link, field: name });
                }
                f[j] = x;
            }
            links.push((
                LinkId(link),
                LinkEstimate {
                    flow: f[0],
                    capacity: f[1],
                    travel_time_s: f[2],
                    travel_time_std_s: f[3],
                    aoi_sum_slots: f[4],
                    mean_aoi_s: f[5],
                },
            ));
        }
        Ok(EstimateBatch {
            cell: u32_at(4),
            slot: u64_at(8),
            published_unix_ms: u64_at(16) as i64,
            links,
        })
    }
}

const FIELDS: [&str; 6] = [
    "flow",
    "capacity",
    "travel_time_s",
    "travel_time_std_s",
    "aoi_sum_slots",
    "mean_aoi_s",
];

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn est(x: f64) -> LinkEstimate {
        LinkEstimate {
            flow: x,
            capacity: 4.0,
            travel_time_s: 31.25,
            travel_time_std_s: 0.5,
            aoi_sum_slots: 2.0 * x,
            mean_aoi_s: 0.25,
        }
    }

    #[test]
    fn a_batch_reads_back_as_written() {
        let b = EstimateBatch {
            cell: 3,
            slot: 77,
            published_unix_ms: 1_766_000_000_123,
            links: vec![(LinkId(0), est(1.0)), (LinkId(9), est(2.0))],
        };
        let bytes = b.encode();
        assert_eq!(bytes.len(), 28 + 2 * 28);
        assert_eq!(EstimateBatch::decode(&bytes, 10), Ok(b));
    }

    #[test]
    fn a_batch_naming_a_link_the_network_lacks_or_a_nan_is_refused() {
        let mut b = EstimateBatch {
            cell: 0,
            slot: 1,
            published_unix_ms: 5,
            links: vec![(LinkId(12), est(1.0))],
        };
        assert_eq!(
            EstimateBatch::decode(&b.encode(), 10),
            Err(DecodeError::UnknownLink {
                link: 12,
                links: 10
            })
        );
        b.links[0] = (LinkId(1), est(f64::NAN));
        assert_eq!(
            EstimateBatch::decode(&b.encode(), 10),
            Err(DecodeError::BadFigure {
                link: 1,
                field: "flow"
            })
        );
        assert_eq!(
            EstimateBatch::decode(b"AGE1", 10),
            Err(DecodeError::Short(4))
        );
        let mut other = b.encode();
        other[3] = b'2';
        assert_eq!(EstimateBatch::decode(&other, 10), Err(DecodeError::Magic));
    }

    proptest! {
        #[test]
        fn any_bytes_decode_or_are_refused_without_panicking(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
            let _ = EstimateBatch::decode(&bytes, 64);
        }

        #[test]
        fn a_valid_header_with_random_rows_never_panics(rows in proptest::collection::vec(any::<[u8; 28]>(), 0..8), extra in 0usize..3) {
            let mut b = EstimateBatch { cell: 1, slot: 2, published_unix_ms: 3, links: vec![] }.encode();
            b[24..28].copy_from_slice(&(rows.len() as u32).to_le_bytes());
            for r in &rows { b.extend_from_slice(r); }
            b.extend(std::iter::repeat_n(0u8, extra));
            let r = EstimateBatch::decode(&b, 1 << 20);
            if extra > 0 {
                let length_error = matches!(r, Err(DecodeError::Length { .. }));
                prop_assert!(length_error, "trailing bytes are a length error");
            }
            if let Ok(batch) = r { prop_assert_eq!(batch.links.len(), rows.len()); }
        }
    }
}
