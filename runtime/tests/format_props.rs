//! Property tests of the blob codec: random valid models round-trip exactly; random bytes and
//! random damage never panic, and any damage to a valid blob is detected.

mod common;

use common::{Net, pool2d};
use omnidrive_runtime::Model;
use omnidrive_runtime::format::*;
use proptest::prelude::*;

/// A random small valid network: conv (random geometry) → optional pool → flatten → dense.
fn arb_net() -> impl Strategy<Value = Net> {
    (
        (4u32..20, 4u32..20, any::<bool>(), any::<u32>()),
        (1u32..5, 1u32..3, 0u32..3, 1u32..20),
        (any::<bool>(), any::<bool>(), 1u32..6, any::<bool>()),
    )
        .prop_map(
            |((h, w, transpose, seed), (k, s, p, cout), (pool, chw, actions, relu))| {
                let mut spec = InputSpec::rgb(h, w, Normalisation::IMAGENET);
                spec.transpose_hw = transpose;
                let mut n = Net::new(spec, seed);
                let p = p.min(k - 1);
                n.conv(cout, [k, k], [s, s], [p; 4], true, relu, None);
                if pool && n.cur.shape.h >= 2 && n.cur.shape.w >= 2 {
                    n.maxpool(pool2d(2, 2, 0));
                }
                let order = if chw {
                    FlattenOrder::Chw
                } else {
                    FlattenOrder::Hwc
                };
                n.flatten(order).dense(actions, false);
                n
            },
        )
}

const NAMES: [&str; 6] = ["a", "b", "c", "d", "e", "f"];

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn valid_models_round_trip(net in arb_net()) {
        let n_actions = net.cur.shape.c as usize;
        let h = net.header(&NAMES[..n_actions]);
        let blob = write::encode_blob(&h, &net.b.weights).unwrap();
        let m = Model::load(&blob).unwrap();
        let mut want = h.clone();
        want.weights_crc32 = m.header().weights_crc32;
        prop_assert_eq!(m.header(), &want);
        prop_assert_eq!(m.weights(), &net.b.weights[..]);
        prop_assert_eq!(blob.len() % 4, 0);
    }

    #[test]
    fn any_damage_to_a_valid_blob_is_detected(net in arb_net(), pos in any::<prop::sample::Index>(), xor in 1u8..=255) {
        let n_actions = net.cur.shape.c as usize;
        let mut blob = net.blob(&NAMES[..n_actions]);
        let i = pos.index(blob.len());
        blob[i] ^= xor;
        prop_assert!(Model::load(&blob).is_err(), "damage at byte {} accepted", i);
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..600), magic in any::<bool>()) {
        let mut b = bytes;
        if magic && b.len() >= 10 {
            b[..8].copy_from_slice(&MAGIC);
            b[8..10].copy_from_slice(&FORMAT_VERSION.to_le_bytes());
        }
        let _ = Model::load(&b);
    }
}
