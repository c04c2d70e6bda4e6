//! `cargo bench --bench bracket`: the bracket-overhead table, with the
//! simulator paced in real time (as `lightprobe bench bracket --realtime`).
fn main() {
    match lightprobe::bench::bracket::run(true, 1280, 960) {
        Ok(rows) => print!("{}", lightprobe::bench::bracket::table(&rows)),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
