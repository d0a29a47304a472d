//! `zeroscene`: server and CLI.
fn main() {
    println!("zeroscene {}", env!("CARGO_PKG_VERSION"));
}
