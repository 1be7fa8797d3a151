//! Median inference latency of an ONNX file at batch 1 with tract (all inputs zero):
//! `cargo run --release -p wqm-policy --example latency_probe -- FILE.onnx`.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args().nth(1).ok_or("usage: latency_probe FILE.onnx")?;
    let mut net = wqm_policy::Network::load(&path)?;
    let inputs: Vec<Vec<f32>> = net.inputs.iter().map(|i| vec![0.1; i.features]).collect();
    let refs: Vec<&[f32]> = inputs.iter().map(|v| v.as_slice()).collect();
    for _ in 0..2000 {
        net.run(&refs)?;
    }
    let mut batches = Vec::new();
    for _ in 0..31 {
        let start = std::time::Instant::now();
        for _ in 0..2000 {
            net.run(&refs)?;
        }
        batches.push(start.elapsed().as_secs_f64() / 2000.0 * 1e6);
    }
    batches.sort_by(f64::total_cmp);
    println!("{path}: median {:.2} us per inference", batches[15]);
    Ok(())
}
