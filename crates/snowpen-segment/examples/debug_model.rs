use snowpen_core::NoProgress;
use snowpen_segment::{data_term, SegmentParams};
use snowpen_synth::{generate, Preset, SynthParams};
fn main() {
    let snr: f64 = std::env::args().nth(1).unwrap().parse().unwrap();
    let mut sp = SynthParams::preset(Preset::Rg);
    sp.shape_zyx_vox = [96; 3];
    sp.ct.snr = Some(snr);
    let smp = generate(&sp.check().unwrap(), &NoProgress).unwrap();
    let t = std::time::Instant::now();
    let (m, _, _) = data_term(&smp.ct.grey, &SegmentParams::default().check().unwrap()).unwrap();
    println!("{:.2}s {:#?}", t.elapsed().as_secs_f64(), m);
    let counts = [0u8,1,2].map(|c| smp.ct.phases.data.iter().filter(|&&p| p == c).count());
    println!("{counts:?}");
}
