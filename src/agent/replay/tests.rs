//! Unit tests of the replay buffer: the ring, sampling, two rewards, and the file format.

use super::file::Fnv;
use super::*;

fn filled(cap: usize, pushes: usize) -> ReplayBuffer {
    fill(ReplayBuffer::new(3, 2, cap), pushes)
}

/// `pushes` transitions into `b`: reward −x and (two-reward buffers) route reward 10x.
fn fill(mut b: ReplayBuffer, pushes: usize) -> ReplayBuffer {
    for i in 0..pushes {
        let x = i as f32;
        let rew = [-x, 10.0 * x];
        b.push(
            &[x, x + 0.5, -x],
            &[x / 100.0, -0.25],
            &rew[..b.rewards()],
            &[x + 1.0, 0.0, 1.0],
            i % 3 == 0,
        );
    }
    b
}

#[test]
fn a_two_reward_buffer_keeps_the_route_reward_beside_the_reward_everywhere() {
    let b = fill(ReplayBuffer::new(3, 2, 4).with_route_reward(), 10);
    assert_eq!(b.rewards(), 2);
    assert_eq!(b.bytes_per_transition(), 2 * 3 * 2 + 5 * 4);
    assert_eq!(b.rew_route.as_deref(), Some(&[80.0, 90.0, 60.0, 70.0][..]));
    let batch = b.sample(16, &mut Rng::new(2, 0));
    assert_eq!(batch.rew_route.len(), 16);
    for (r, q) in batch.rew.iter().zip(&batch.rew_route) {
        assert_eq!(*q, -10.0 * r);
    }
    assert!(filled(4, 3)
        .sample(2, &mut Rng::new(2, 0))
        .rew_route
        .is_empty());
    let mut bytes = Vec::new();
    b.save(&mut bytes).unwrap();
    let back = ReplayBuffer::load(bytes.as_slice()).unwrap();
    assert_eq!(back, b);
    let mut cut = bytes.clone();
    cut.truncate(bytes.len() - 8 - 4 * 4 - 2);
    assert!(matches!(
        ReplayBuffer::load(cut.as_slice()),
        Err(ReplayError::Truncated("rew_route"))
    ));
}

#[test]
#[should_panic(expected = "replay push: rewards")]
fn a_two_reward_buffer_refuses_a_transition_with_one_reward() {
    let mut b = ReplayBuffer::new(1, 1, 4).with_route_reward();
    b.push(&[0.0], &[0.0], &[1.0], &[0.0], false);
}

#[test]
fn a_version_1_file_still_reads_as_a_one_reward_buffer() {
    let b = filled(7, 12);
    let mut v2 = Vec::new();
    b.save(&mut v2).unwrap();
    // Version 1: no `rewards` field (bytes 52..60), version 1, its own checksum.
    let mut v1 = v2[..8].to_vec();
    v1.extend(1u32.to_le_bytes());
    v1.extend(&v2[12..52]);
    v1.extend(&v2[60..v2.len() - 8]);
    let mut h = Fnv::new();
    h.update(&v1[8..]);
    v1.extend(h.finish().to_le_bytes());
    assert_eq!(ReplayBuffer::load(v1.as_slice()).unwrap(), b);
    let mut three = v2.clone();
    three[52] = 3;
    let e = ReplayBuffer::load(three.as_slice()).unwrap_err();
    assert!(e.to_string().contains("3 rewards per transition"), "{e}");
}

#[test]
fn the_ring_wraps_around_and_keeps_the_newest() {
    let b = filled(4, 10);
    assert_eq!((b.len(), b.cursor), (4, 2));
    // Slots hold pushes 8, 9, 6, 7.
    assert_eq!(b.rew, [-8.0, -9.0, -6.0, -7.0]);
    assert_eq!(b.obs[0].to_f32(), 8.0);
    assert_eq!(b.done, [0.0, 1.0, 1.0, 0.0]);
    assert_eq!(b.obs.len(), 12);
    assert!(
        b.obs.capacity() <= 12,
        "never grows past capacity: {}",
        b.obs.capacity()
    );
    let partial = filled(100, 3);
    assert_eq!((partial.len(), partial.cursor), (3, 3));
}

#[test]
fn storage_grows_lazily() {
    let b = ReplayBuffer::new(100, 5, 1_000_000);
    assert_eq!(b.obs.capacity(), 0);
    assert_eq!(b.bytes_per_transition(), 2 * 100 * 2 + 7 * 4);
    assert_eq!(b.rewards(), 1);
    let b = filled(1_000_000, 5);
    assert!(b.obs.capacity() < 10_000, "{}", b.obs.capacity());
}

#[test]
fn sampled_batches_have_the_right_shapes_and_consistent_rows() {
    let b = filled(50, 20);
    let mut rng = Rng::new(5, 0);
    let batch = b.sample(64, &mut rng);
    assert_eq!(batch.n, 64);
    assert_eq!(
        (batch.obs.len(), batch.next_obs.len(), batch.act.len()),
        (192, 192, 128)
    );
    assert_eq!((batch.rew.len(), batch.done.len()), (64, 64));
    for j in 0..64 {
        let x = batch.obs[j * 3];
        assert_eq!(batch.rew[j], -x);
        assert_eq!(batch.next_obs[j * 3], x + 1.0);
        assert_eq!(batch.done[j], if (x as usize) % 3 == 0 { 1.0 } else { 0.0 });
    }
    let mut seen: Vec<f32> = batch.rew.clone();
    seen.sort_by(f32::total_cmp);
    seen.dedup();
    assert!(seen.len() > 10, "uniform over the buffer");
}

#[test]
fn save_and_load_round_trip_exactly() {
    let b = filled(7, 12);
    let mut bytes = Vec::new();
    b.save(&mut bytes).unwrap();
    let back = ReplayBuffer::load(bytes.as_slice()).unwrap();
    assert_eq!(back, b);
    let (mut r1, mut r2) = (Rng::new(9, 1), Rng::new(9, 1));
    assert_eq!(back.sample(5, &mut r1), b.sample(5, &mut r2));
    let mut e = Vec::new();
    ReplayBuffer::new(1, 1, 3).save(&mut e).unwrap();
    assert!(ReplayBuffer::load(e.as_slice()).unwrap().is_empty());
}

#[test]
fn truncated_or_corrupt_files_are_rejected() {
    let b = filled(7, 12);
    let mut bytes = Vec::new();
    b.save(&mut bytes).unwrap();
    for cut in [0, 5, 20, bytes.len() / 2, bytes.len() - 1] {
        let e = ReplayBuffer::load(&bytes[..cut]).unwrap_err();
        assert!(matches!(e, ReplayError::Truncated(_)), "cut {cut}: {e}");
        assert!(e.to_string().contains("truncated"));
    }
    let mut flipped = bytes.clone();
    flipped[70] ^= 0x10;
    assert!(matches!(
        ReplayBuffer::load(flipped.as_slice()),
        Err(ReplayError::Corrupt(_))
    ));
    let mut magic = bytes.clone();
    magic[0] = b'X';
    assert!(matches!(
        ReplayBuffer::load(magic.as_slice()),
        Err(ReplayError::BadMagic)
    ));
    let mut version = bytes.clone();
    version[8] = 9;
    assert!(matches!(
        ReplayBuffer::load(version.as_slice()),
        Err(ReplayError::Version { got: 9, .. })
    ));
    // A huge declared length fails at the end of the data, not in an allocation.
    let mut huge = bytes.clone();
    huge[28..36].copy_from_slice(&(1u64 << 40).to_le_bytes());
    huge[36..44].copy_from_slice(&0u64.to_le_bytes());
    huge[44..52].copy_from_slice(&(1u64 << 40).to_le_bytes());
    assert!(matches!(
        ReplayBuffer::load(huge.as_slice()),
        Err(ReplayError::Truncated("obs"))
    ));
}
