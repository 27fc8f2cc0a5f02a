//! Regenerates the shipped `bow-orb` vocabulary from train-scene renders:
//! `cargo run --release -p navi-place --example place_vocab [out-path]`.

fn main() -> anyhow::Result<()> {
    let out = std::env::args()
        .nth(1)
        .unwrap_or_else(|| concat!(env!("CARGO_MANIFEST_DIR"), "/assets/bow_orb_v1.bin").into());
    let vocab = navi_place::Vocabulary::build_from_train()?;
    std::fs::write(&out, vocab.to_bytes())?;
    println!("wrote {} words to {out}", vocab.words.len());
    Ok(())
}
