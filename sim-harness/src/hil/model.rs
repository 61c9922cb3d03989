//! The stand-in model for oracle-driven HIL runs. The firmware refuses to start without a
//! verified model blob; when the policy under test is the oracle teacher (driving through
//! the firmware's teleop path, because no student is bundled yet), the firmware still
//! needs *a* blob. This one is tiny and honest about itself: name `hil-placeholder`,
//! constant uniform logits (zero weights), any camera size area-resized to 2×2. It never
//! decides anything in teleop mode.

use omnidrive_runtime::format::write::encode_blob;
use omnidrive_runtime::format::{
    Dense, FlattenOrder, Header, InputSpec, Normalisation, Op, OpKind, Shape, TensorRef, WeightRef,
};

use super::failure::{HilError, HilResult};

/// Name recorded in the placeholder blob (and shown in `Fw_Model_Info`).
pub const PLACEHOLDER_NAME: &str = "hil-placeholder";

/// Encodes the placeholder blob (see the module docs).
pub fn placeholder_blob() -> HilResult<Vec<u8>> {
    let t = |offset, c| TensorRef { offset, shape: Shape { h: 1, w: 1, c } };
    let input = TensorRef { offset: 0, shape: Shape { h: 2, w: 2, c: 3 } };
    let (flat, logits) = (t(12, 12), t(24, 4));
    let mut header = Header::new(PLACEHOLDER_NAME, InputSpec::rgb(2, 2, Normalisation::Unit), input, logits);
    let err = |what: &str| HilError::Setup(format!("placeholder model: {what}"));
    header
        .ops
        .push(Op { kind: OpKind::Flatten { order: FlattenOrder::Chw }, input, output: flat })
        .map_err(|_| err("op table full"))?;
    header
        .ops
        .push(Op {
            kind: OpKind::Dense(Dense {
                weights: WeightRef { offset: 0, len: 48 },
                bias: Some(WeightRef { offset: 48, len: 4 }),
                relu: false,
            }),
            input: flat,
            output: logits,
        })
        .map_err(|_| err("op table full"))?;
    for a in ["+x", "-x", "+y", "-y"] {
        header.actions.push(a).map_err(|_| err("action table full"))?;
    }
    header.arena_len = 28;
    header.macs = 48;
    encode_blob(&header, &[0.0f32; 52]).map_err(|e| err(&format!("{e:?}")))
}
