//! Developer automation (`cargo xtask …`); work in progress.
fn main() {
    eprintln!("xtask: no task yet");
}
