//! `lbr-hil`: the hardware-in-the-loop rig.
fn main() {
    eprintln!("lbr-hil: not yet implemented");
    std::process::exit(2);
}
