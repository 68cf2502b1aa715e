use snowpen_core::voxel::{label_components, Connectivity, edt, Outside};
use snowpen_core::NoProgress;
use snowpen_segment::{run, SegmentParams};
use snowpen_synth::{generate, Preset, SynthParams};
fn main() {
    let snr: f64 = std::env::args().nth(1).unwrap().parse().unwrap();
    let r: f64 = std::env::args().nth(2).unwrap().parse().unwrap();
    let mut sp = SynthParams::preset(Preset::Rg);
    sp.shape_zyx_vox = [96; 3];
    sp.ct.snr = Some(snr);
    let smp = generate(&sp.check().unwrap(), &NoProgress).unwrap();
    let mut p = SegmentParams::default();
    p.min_feature_radius_um = Some(r * 10.0);
    let out = run(&smp.ct.grey, &p.check().unwrap(), &NoProgress).unwrap();
    let ice = out.phases.data.mapv(|v| v == 1);
    let (lab, n) = label_components(ice.view(), Connectivity::TwentySix);
    let bub = smp.ct.phases.data.mapv(|v| v != 2);
    let db = edt(bub.view(), [1.0;3], Outside::Foreground);
    let mut size = vec![0usize; n as usize + 1];
    let mut near_b = vec![0usize; n as usize + 1];
    let mut first = vec![None; n as usize + 1];
    for ((k,j,i), &l) in lab.indexed_iter() { if l>0 { size[l as usize]+=1; if db[[k,j,i]] <= 3.0 { near_b[l as usize]+=1; } if first[l as usize].is_none() { first[l as usize] = Some((k,j,i)); } } }
    for l in 1..=n as usize { if size[l] < 1000 { println!("comp {l}: size {} near_bubble {} at {:?}", size[l], near_b[l], first[l]); } }
    // error breakdown
    let t = &smp.ct.phases.data; let s = &out.phases.data;
    let mut fp_near_b = 0; let mut fp = 0; let mut fn_ = 0;
    for ((k,j,i), &tv) in t.indexed_iter() { let sv = s[[k,j,i]]; if sv==1 && tv!=1 { fp+=1; if db[[k,j,i]]<=3.0 { fp_near_b+=1; } } if sv!=1 && tv==1 { fn_+=1; } }
    println!("false ice {fp} (near bubble {fp_near_b}), missed ice {fn_}, total {}", t.len());
    println!("{}", out.summary.grey_model.decision);
    let sm = snowpen_segment::filter::gaussian_filter(smp.ct.grey.data.view(), 1.0);
    let (k, j) = (93usize, 76usize);
    for i in 30..56 { println!("x {i}: grey {} smooth {:.0} truth {} seg {} db {:.1}", smp.ct.grey.data[[k,j,i]], sm[[k,j,i]], t[[k,j,i]], s[[k,j,i]], db[[k,j,i]]); }
    println!("model {:?}", out.summary.grey_model.classes);
    println!("smoothed std {}", out.summary.grey_model.smoothed_std);
    println!("pv voxels {}, bubbles {}", out.summary.partial_volume_voxels, out.summary.bubbles);
}
#[allow(dead_code)]
fn unused() {}
