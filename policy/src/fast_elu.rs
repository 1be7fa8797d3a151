//! ONNX `Elu` as one in-place element-wise pass.
//!
//! tract lowers `Elu` to five element-wise operators (exp, sub, mul, compare, select) with an
//! intermediate tensor each; on the seed-sized actor that made Elu cost about as much as the three
//! matrix products (19.4 us against 16.4 us for the same network with Relu). This operator computes
//! `x < 0 ? alpha (exp(x) - 1) : x` in place, in one pass.

use tract_onnx::model::ParsingContext;
use tract_onnx::pb::NodeProto;
use tract_onnx::prelude::*;
use tract_onnx::tract_core::ops::element_wise::ElementWiseMiniOp;
use tract_onnx::tract_hir::infer::InferenceOp;
use tract_onnx::tract_hir::ops::element_wise::ElementWiseOp;
use tract_onnx::tract_hir::ops::expandable::expand;

#[derive(Debug, Clone)]
struct FastElu {
    alpha: f32,
}

impl PartialEq for FastElu {
    fn eq(&self, other: &Self) -> bool {
        self.alpha.to_bits() == other.alpha.to_bits()
    }
}

impl Eq for FastElu {}

impl ElementWiseMiniOp for FastElu {
    fn name(&self) -> String {
        "FastElu".to_string()
    }

    fn eval_in_place(&self, t: &mut Tensor, _out_dt: Option<DatumType>) -> TractResult<()> {
        let alpha = self.alpha;
        let mut view = t.try_as_plain_ram_mut()?;
        for x in view.as_slice_mut::<f32>()? {
            if *x < 0.0 {
                *x = alpha * x.exp_m1();
            }
        }
        Ok(())
    }
}

/// The ONNX builder registered for `Elu` (attribute `alpha`, default 1).
pub(crate) fn elu(_ctx: &ParsingContext<'_>, node: &NodeProto) -> TractResult<(Box<dyn InferenceOp>, Vec<String>)> {
    let alpha = node.get_attr_opt("alpha")?.unwrap_or(1.0);
    Ok((expand(ElementWiseOp(Box::new(FastElu { alpha }))), vec![]))
}
