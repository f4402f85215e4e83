//! Unit tests of the libtorch helpers: devices, counters, tensor conversion, build_agent.

use super::*;

#[test]
fn devices_parse_and_unavailable_cuda_is_a_clear_error() {
    assert_eq!(parse_device("cpu").unwrap(), Device::Cpu);
    assert_eq!(parse_device("auto").unwrap(), Device::cuda_if_available());
    if !tch::Cuda::is_available() {
        let e = parse_device("cuda").unwrap_err().to_string();
        assert!(e.contains("no CUDA device"), "{e}");
        assert!(parse_device("cuda:1").is_err());
    }
    assert!(parse_device("tpu")
        .unwrap_err()
        .to_string()
        .contains("unknown device"));
}

#[test]
fn counters_round_trip_through_f32_limbs() {
    for t in [0u64, 1, 65_535, 65_536, 123_456_789_012, u64::MAX] {
        let a = NamedArray {
            name: "c".into(),
            shape: vec![4],
            data: encode_counter(t),
        };
        assert_eq!(decode_counter(&a).unwrap(), t);
    }
}

#[test]
fn with_done_the_target_is_exactly_the_reward() {
    let r = Tensor::from_slice(&[0.3f32, -1.7, 2.5]);
    let next = Tensor::from_slice(&[1e6f32, -4.0, 0.123]);
    let y = td_target(&r, &Tensor::from_slice(&[1.0f32, 1.0, 0.0]), &next, 0.9);
    let y = tensor_to_vec(&y);
    assert_eq!(y[..2], [0.3, -1.7]);
    assert!((y[2] - (2.5 + 0.9 * 0.123)).abs() < 1e-6);
}

#[test]
fn named_arrays_and_tensors_convert_both_ways() {
    let a = NamedArray {
        name: "x".into(),
        shape: vec![2, 3],
        data: (0..6).map(|i| i as f32).collect(),
    };
    let t = named_to_tensor(&a, Device::Cpu).unwrap();
    assert_eq!(t.size(), [2, 3]);
    assert_eq!(tensor_to_named("x", &t), a);
    let bad = NamedArray {
        data: vec![0.0; 5],
        ..a
    };
    assert!(matches!(
        named_to_tensor(&bad, Device::Cpu),
        Err(AgentError::ShapeMismatch { .. })
    ));
}

#[test]
fn build_agent_validates_its_inputs() {
    let cfg = test_util::tiny(Algo::Sac);
    assert!(build_agent(
        &AgentConfig {
            gamma: 2.0,
            ..cfg.clone()
        },
        3,
        2,
        Device::Cpu
    )
    .is_err());
    assert!(build_agent(&cfg, 0, 2, Device::Cpu).is_err());
    let a = build_agent(&cfg, 3, 2, Device::Cpu).unwrap();
    assert_eq!((a.algo(), a.obs_dim(), a.act_dim()), (Algo::Sac, 3, 2));
}
