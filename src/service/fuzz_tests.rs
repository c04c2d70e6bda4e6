//! Bounded fuzzing on stable Rust (cargo-fuzz needs nightly): the request
//! parser and the config loader get random bytes and mutations of valid
//! inputs — bit flips, truncations, splices, duplicated and deleted runs,
//! and hostile values — and must answer `Ok` or a message, never panic or
//! hang; a `req` the parser reads is always the line's own. Deterministic
//! seeds, so a failure reproduces; 30 000 requests and 3 000 configs per
//! run (under a second or two).

use std::path::Path;

use super::proto::{parse, parse_call};
use crate::config::Config;
use crate::rng::Rng;

/// One mutation of `seed`.
fn mutate(rng: &mut Rng, seed: &[u8], dictionary: &[&[u8]]) -> Vec<u8> {
    let mut v = seed.to_vec();
    let below = |rng: &mut Rng, n: usize| (rng.next_u64() % n.max(1) as u64) as usize;
    for _ in 0..1 + below(rng, 4) {
        let at = below(rng, v.len() + 1);
        match below(rng, 6) {
            0 if !v.is_empty() => {
                let k = below(rng, v.len());
                v[k] ^= 1 << below(rng, 8);
            }
            1 => v.truncate(at),
            2 => {
                let d = dictionary[below(rng, dictionary.len())];
                v.splice(at..at, d.iter().copied());
            }
            3 if at < v.len() => {
                let end = (at + below(rng, 16)).min(v.len());
                v.drain(at..end);
            }
            4 => {
                let end = (at + below(rng, 32)).min(v.len());
                let run = v[at..end].to_vec();
                v.splice(at..at, run);
            }
            _ => v.insert(at.min(v.len()), rng.next_u64() as u8),
        }
    }
    v
}

#[test]
fn the_request_parser_never_panics() {
    let seeds: [&[u8]; 7] = [
        br#"{"cmd":"status"}"#,
        br#"{"cmd":"capture","auto":false,"stops":["1/200","1/30","2"]}"#,
        br#"{"cmd":"get","id":"capture-20261213T081158Z-sim-1"}"#,
        br#"{"cmd":"cancel","id":"job-3"}"#,
        br#"{"cmd":"subscribe"}"#,
        br#"{"cmd":"list"}"#,
        br#"{"cmd":"confirm","id":"job-2"}"#,
    ];
    let dict: [&[u8]; 12] = [
        b"\"",
        b"{",
        b"}",
        b"[",
        b"]",
        b"\\u0000",
        b"1e999",
        b"-0",
        b"null",
        b"\"cmd\"",
        b"\xff\xfe",
        b"\"1/0\"",
    ];
    let mut rng = Rng::new(7);
    let (mut ok, mut err) = (0, 0);
    for k in 0..20_000 {
        let input = if k % 10 == 0 {
            (0..rng.next_u64() % 200).map(|_| rng.next_u64() as u8).collect()
        } else {
            mutate(&mut rng, seeds[k % seeds.len()], &dict)
        };
        match parse(&input, 4096) {
            Ok(_) => ok += 1,
            Err(m) => {
                assert!(!m.is_empty());
                err += 1;
            }
        }
    }
    // Deep nesting is refused by serde_json's recursion limit, not a stack overflow.
    let deep = format!("{}{}", "[".repeat(100_000), "]".repeat(100_000));
    assert!(parse(deep.as_bytes(), 1 << 20).is_err());
    assert!(ok > 100 && err > 10_000, "{ok} parsed, {err} refused");
}

#[test]
fn a_req_that_is_echoed_is_the_one_sent() {
    let seeds: [&[u8]; 4] = [
        br#"{"cmd":"status","req":"a-1"}"#,
        br#"{"req":17,"cmd":"capture","stops":["1/200","1/30"]}"#,
        br#"{"cmd":"get","id":"capture-1","req":-2.5e3}"#,
        br#"{"cmd":"fly","req":"\u00e9"}"#,
    ];
    let dict: [&[u8]; 8] = [b"\"", b"{", b"}", b",\"req\":", b"null", b"true", b"1e999", b"[1]"];
    let mut rng = Rng::new(13);
    let mut echoed = 0;
    for k in 0..10_000 {
        let input = mutate(&mut rng, seeds[k % seeds.len()], &dict);
        let req = match parse_call(&input, 4096) {
            Ok(call) => call.req,
            Err(refused) => {
                assert!(!refused.message.is_empty());
                refused.req
            }
        };
        let Some(req) = req else { continue };
        // Whatever was read must be the input's own "req", a string or a number.
        // (The parser trims Unicode whitespace, as `str::trim` does.)
        let text = std::str::from_utf8(&input).expect("a req comes only from UTF-8");
        let sent: serde_json::Value = serde_json::from_str(text.trim()).expect("a req comes only from JSON");
        let back = serde_json::to_value(&req).unwrap();
        assert!(back.is_string() || back.is_number(), "{back}");
        assert_eq!(sent["req"], back, "{}", String::from_utf8_lossy(&input));
        echoed += 1;
    }
    assert!(echoed > 500, "{echoed}");
}

#[test]
fn the_config_loader_never_panics() {
    let seed = include_bytes!("../../configs/sim.toml");
    let dict: [&[u8]; 10] = [
        b"nan",
        b"inf",
        b"-1",
        b"1e308",
        b"\"\"",
        b"[",
        b"]]",
        b"= =",
        b"\n[service]\nqueue = 0\n",
        b"\n[sim]\nwidth = 0\n",
    ];
    let mut rng = Rng::new(11);
    let mut refused = 0;
    for _ in 0..3_000 {
        let input = mutate(&mut rng, seed, &dict);
        let text = String::from_utf8_lossy(&input);
        if let Err(e) = Config::parse(&text, Path::new("fuzz.toml")) {
            assert!(!e.to_string().is_empty());
            refused += 1;
        }
    }
    assert!(refused > 500, "{refused}");
}
