//! The same MLP and loss as `candle_mlp`, on burn's ndarray backend with autodiff, Adam at 1e-3.
use burn::backend::{Autodiff, NdArray};
use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::optim::{AdamConfig, GradientsParams, Optimizer};
use burn::tensor::{backend::Backend, Distribution, Tensor};

#[derive(Module, Debug)]
struct Mlp<B: Backend> { l1: Linear<B>, l2: Linear<B>, l3: Linear<B> }

fn elu<B: Backend>(x: Tensor<B, 2>) -> Tensor<B, 2> {
    x.clone().clamp_min(0.0) + (x.clamp_max(0.0).exp() - 1.0)
}

impl<B: Backend> Mlp<B> {
    fn new(d: &B::Device) -> Self {
        Self { l1: LinearConfig::new(93, 256).init(d), l2: LinearConfig::new(256, 128).init(d), l3: LinearConfig::new(128, 22).init(d) }
    }
    fn forward(&self, x: Tensor<B, 2>) -> Tensor<B, 2> {
        let h = elu(self.l1.forward(x));
        let h = elu(self.l2.forward(h));
        self.l3.forward(h)
    }
}

type B = Autodiff<NdArray<f32>>;

fn main() {
    let d = Default::default();
    let mut model: Mlp<B> = Mlp::new(&d);
    let mut opt = AdamConfig::new().init();
    for batch in [512usize, 4096] {
        let x = Tensor::<B, 2>::random([batch, 93], Distribution::Normal(0.0, 1.0), &d);
        let y = Tensor::<B, 2>::random([batch, 22], Distribution::Normal(0.0, 1.0), &d);
        let mut step = |model: Mlp<B>| {
            let loss = (model.forward(x.clone()) - y.clone()).powf_scalar(2.0).mean();
            let g = GradientsParams::from_grads(loss.backward(), &model);
            let v: f32 = loss.into_scalar();
            (opt.step(1e-3, model, g), v)
        };
        for _ in 0..5 { model = step(model).0; }
        let n = 50;
        let t0 = std::time::Instant::now();
        let mut last = 0.0;
        for _ in 0..n { let (m, v) = step(model); model = m; last = v; }
        let dt = t0.elapsed().as_secs_f64() / n as f64;
        let t1 = std::time::Instant::now();
        for _ in 0..n { let _ = model.forward(x.clone()).into_data(); }
        let inf = t1.elapsed().as_secs_f64() / n as f64;
        println!("burn-ndarray batch {batch}: train step {:.2} ms, forward {:.2} ms, loss {last:.4}", dt * 1e3, inf * 1e3);
    }
}
