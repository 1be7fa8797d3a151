//! A 93-256-128-22 ELU MLP (the seed's actor size class), mean-squared loss, AdamW at 1e-3:
//! milliseconds per training step (forward, backward, update) and per forward pass.
use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{linear, AdamW, Linear, Optimizer, ParamsAdamW, VarBuilder, VarMap};

struct Mlp { l1: Linear, l2: Linear, l3: Linear }

impl Mlp {
    fn new(vb: VarBuilder) -> candle_core::Result<Self> {
        Ok(Self { l1: linear(93, 256, vb.pp("l1"))?, l2: linear(256, 128, vb.pp("l2"))?, l3: linear(128, 22, vb.pp("l3"))? })
    }
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let h = self.l1.forward(x)?.elu(1.0)?;
        let h = self.l2.forward(&h)?.elu(1.0)?;
        self.l3.forward(&h)
    }
}

fn main() -> candle_core::Result<()> {
    let dev = Device::Cpu;
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
    let m = Mlp::new(vb)?;
    let mut opt = AdamW::new(varmap.all_vars(), ParamsAdamW { lr: 1e-3, ..Default::default() })?;
    for batch in [512usize, 4096] {
        let x = Tensor::randn(0f32, 1f32, (batch, 93), &dev)?;
        let y = Tensor::randn(0f32, 1f32, (batch, 22), &dev)?;
        for _ in 0..5 {
            let loss = (m.forward(&x)? - &y)?.sqr()?.mean_all()?;
            opt.backward_step(&loss)?;
        }
        let n = 50;
        let t0 = std::time::Instant::now();
        let mut last = 0.0;
        for _ in 0..n {
            let loss = (m.forward(&x)? - &y)?.sqr()?.mean_all()?;
            opt.backward_step(&loss)?;
            last = loss.to_scalar::<f32>()?;
        }
        let dt = t0.elapsed().as_secs_f64() / n as f64;
        let t1 = std::time::Instant::now();
        for _ in 0..n { let _ = m.forward(&x)?; }
        let inf = t1.elapsed().as_secs_f64() / n as f64;
        println!("candle batch {batch}: train step {:.2} ms, forward {:.2} ms, loss {last:.4}", dt * 1e3, inf * 1e3);
    }
    Ok(())
}
