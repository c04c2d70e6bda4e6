//! The Huffman coder that ends OpenEXR's PIZ compression, encoder side
//! (the `exr` crate decodes). The format is OpenEXR's `hufCompress`
//! (OpenEXR, `ImfHuf.cpp`; the file layout in "OpenEXR File Layout",
//! "PIZ"):
//!
//! - a 20-byte header: the first and last symbol with a code (`im`, `iM`,
//!   the run-length pseudo-symbol `iM` included), the packed table's length
//!   in bytes, the data's length in bits, and a reserved 0, all u32 LE;
//! - the table: each symbol's code length in 6 bits from `im` to `iM`, runs
//!   of zero lengths packed as 59–62 (2–5 zeros) or 63 + 8 bits (6–261);
//! - the data, MSB first: each symbol's code, a run of 2–256 equal symbols
//!   as the symbol, the pseudo-symbol and the run length less one in 8 bits
//!   where that is shorter.
//!
//! Codes are canonical (only lengths are stored): lengths from a Huffman
//! tree, codes assigned from the longest length down. Building the tree
//! was the part of PIZ that dominated writing a radiance map (the low words
//! of f32 samples take most of the 65 537 symbols): the `exr` crate sifts a
//! binary heap and walks linked lists; here one sort and two queues
//! ([`lengths`]). Every Huffman tree codes the data in the same number of
//! bits; trees differ only where frequencies tie, so a block's size can
//! differ from the crate's by the odd bit of a run or the table (tested:
//! the same length sum, and the same file size to 0.1%).

/// Symbols: every u16, plus the run-length pseudo-symbol.
const SYMBOLS: usize = (1 << 16) + 1;
/// Longest code the table's 6-bit lengths allow (59–63 are zero runs).
const MAX_LENGTH: u8 = 58;
const SHORT_ZEROCODE_RUN: u64 = 59;
const LONG_ZEROCODE_RUN: u64 = 63;
const SHORTEST_LONG_RUN: usize = 2 + (LONG_ZEROCODE_RUN - SHORT_ZEROCODE_RUN) as usize;
const LONGEST_LONG_RUN: usize = 255 + SHORTEST_LONG_RUN;
/// Bits of a heap key below the frequency: the symbol index.
const INDEX_BITS: u32 = 17;

/// MSB-first bit writer.
struct Bits {
    out: Vec<u8>,
    acc: u64,
    held: u32,
}

impl Bits {
    fn new(out: Vec<u8>) -> Bits {
        Bits { out, acc: 0, held: 0 }
    }

    /// Appends the low `n` bits of `v` (`v < 2ⁿ`). Fewer than 32 bits are
    /// held between calls, so a code of up to 32 bits fits the 64-bit
    /// accumulator; whole 32-bit words go out at once. Longer codes (rare:
    /// only for very skewed frequencies) go in two steps.
    #[inline(always)]
    fn put(&mut self, n: u32, v: u64) {
        if n > 32 {
            return self.put_long(n, v);
        }
        self.acc = (self.acc << n) | v;
        self.held += n;
        if self.held >= 32 {
            self.held -= 32;
            self.out
                .extend_from_slice(&((self.acc >> self.held) as u32).to_be_bytes());
        }
    }

    #[cold]
    #[inline(never)]
    fn put_long(&mut self, n: u32, v: u64) {
        self.put(n - 32, v >> 32);
        self.put(32, v & 0xffff_ffff);
    }

    /// Moves the whole bytes held to the output (fewer than 8 bits stay).
    fn drain(&mut self) {
        while self.held >= 8 {
            self.held -= 8;
            self.out.push((self.acc >> self.held) as u8);
        }
    }

    /// The bytes (the last one padded with zeros) and the bit count.
    fn finish(mut self) -> (Vec<u8>, u64) {
        self.drain();
        let bits = self.out.len() as u64 * 8 + u64::from(self.held);
        if self.held > 0 {
            self.out.push((self.acc << (8 - self.held)) as u8);
        }
        (self.out, bits)
    }
}

/// Code lengths for `freq` (non-zero where a symbol occurs), or `None` if a
/// code would exceed [`MAX_LENGTH`] bits (it cannot for fewer than ~10⁹
/// symbols: the longest code grows with the log of the count).
///
/// Huffman's tree by van Leeuwen's two queues ("On the construction of
/// Huffman trees", ICALP 1976): the symbols sorted by frequency, and the
/// joined nodes, which are made in order of frequency, so the two least
/// frequent nodes are always at the queues' fronts. Ties go to the symbol
/// queue, which keeps the longest code short.
fn lengths(freq: &[u64], first: usize, last: usize) -> Option<Vec<u8>> {
    let leaves = sort_by_frequency(
        (first..=last)
            .filter(|&i| freq[i] > 0)
            .map(|i| (freq[i] << INDEX_BITS) | i as u64)
            .collect(),
    );
    let n = leaves.len();
    // `compress` always adds the run-length pseudo-symbol: two or more.
    if n < 2 {
        return None;
    }
    // Nodes 0..n are the sorted symbols, n.. the joined nodes.
    let mut weight: Vec<u64> = leaves.iter().map(|k| k >> INDEX_BITS).collect();
    weight.reserve(n);
    let mut parent = vec![u32::MAX; 2 * n - 1];
    let (mut leaf, mut joined) = (0usize, n);
    for _ in 1..n {
        let mut take = || {
            let k = if leaf < n && (joined >= weight.len() || weight[leaf] <= weight[joined]) {
                leaf += 1;
                leaf - 1
            } else {
                joined += 1;
                joined - 1
            };
            (k, weight[k])
        };
        let ((a, wa), (b, wb)) = (take(), take());
        parent[a] = weight.len() as u32;
        parent[b] = weight.len() as u32;
        weight.push(wa + wb);
    }
    // Depths top-down: a parent is always made after its children.
    let mut depth = vec![0u8; 2 * n - 1];
    for k in (0..2 * n - 1).rev() {
        let p = parent[k];
        if p != u32::MAX {
            depth[k] = depth[p as usize].checked_add(1)?;
        }
    }
    let mut len = vec![0u8; SYMBOLS];
    for (k, key) in leaves.iter().enumerate() {
        if depth[k] > MAX_LENGTH {
            return None;
        }
        len[(key & ((1 << INDEX_BITS) - 1)) as usize] = depth[k];
    }
    Some(len)
}

/// Bits per digit of [`sort_by_frequency`].
const RADIX_BITS: u32 = 11;

/// `keys` (frequency << [`INDEX_BITS`] | symbol, in symbol order) sorted
/// as `sort_unstable` would sort them: a stable LSD radix sort on the
/// frequency bits alone, [`RADIX_BITS`] at a time, keeps equal frequencies
/// in symbol order. Two passes for a block's counts (under 2²² symbols),
/// where a comparison sort of 65 537 keys took 7% of a PIZ write.
fn sort_by_frequency(keys: Vec<u64>) -> Vec<u64> {
    let top = keys.iter().map(|k| k >> INDEX_BITS).max().unwrap_or(0);
    let end = INDEX_BITS + (64 - top.leading_zeros());
    let (mut src, mut dst) = (keys, Vec::new());
    let mut shift = INDEX_BITS;
    while shift < end {
        let digit = |k: u64| ((k >> shift) & ((1 << RADIX_BITS) - 1)) as usize;
        let mut at = vec![0usize; 1 << RADIX_BITS];
        for &k in &src {
            at[digit(k)] += 1;
        }
        let mut sum = 0;
        for a in at.iter_mut() {
            (*a, sum) = (sum, sum + *a);
        }
        dst.clear();
        dst.resize(src.len(), 0);
        for &k in &src {
            let d = digit(k);
            dst[at[d]] = k;
            at[d] += 1;
        }
        std::mem::swap(&mut src, &mut dst);
        shift += RADIX_BITS;
    }
    src
}

/// Canonical codes for `len`: OpenEXR's `hufCanonicalCodeTable` (the
/// decoder rebuilds the same from the lengths).
fn canonical(len: &[u8]) -> Vec<u64> {
    let mut count = [0u64; MAX_LENGTH as usize + 1];
    for &l in len {
        count[l as usize] += 1;
    }
    let mut c = 0u64;
    for l in (1..=MAX_LENGTH as usize).rev() {
        let next = (c + count[l]) >> 1;
        count[l] = c;
        c = next;
    }
    len.iter()
        .map(|&l| {
            if l == 0 {
                return 0;
            }
            let code = count[l as usize];
            count[l as usize] += 1;
            code
        })
        .collect()
}

/// Writes the code lengths from `first` to `last`, zero runs packed.
fn pack_table(len: &[u8], first: usize, last: usize, bits: &mut Bits) {
    let mut i = first;
    while i <= last {
        if len[i] == 0 {
            let mut run = 1;
            while i < last && run < LONGEST_LONG_RUN && len[i + 1] == 0 {
                i += 1;
                run += 1;
            }
            if run >= SHORTEST_LONG_RUN {
                bits.put(6, LONG_ZEROCODE_RUN);
                bits.put(8, (run - SHORTEST_LONG_RUN) as u64);
                i += 1;
                continue;
            }
            if run >= 2 {
                bits.put(6, SHORT_ZEROCODE_RUN + run as u64 - 2);
                i += 1;
                continue;
            }
        }
        bits.put(6, u64::from(len[i]));
        i += 1;
    }
}

/// Codes `data` with `packed` (code << 6 | length per symbol; `rlc` the
/// run-length pseudo-symbol). A run of 2–256 equal words is the code
/// repeated, or (as OpenEXR's `sendCode`, only where strictly shorter) the
/// code once, the pseudo-symbol's code and the count less one in 8 bits.
/// The bit writer's state is in locals: the loop's only memory traffic is
/// the data, the table and the output, so the table's loads overlap.
fn encode<T: Copy + Into<u64>>(data: &[u16], packed: &[T], rlc: usize, bits: Bits) -> Bits {
    let Bits {
        mut out,
        mut acc,
        mut held,
    } = bits;
    // A word costs at most 8 bytes (4 where codes fit a u32 table).
    out.reserve(std::mem::size_of::<T>() * data.len() + 8);
    let mut put32 = |n: u32, v: u64| {
        acc = (acc << n) | v;
        held += n;
        if held >= 32 {
            held -= 32;
            out.extend_from_slice(&((acc >> held) as u32).to_be_bytes());
        }
    };
    // Fewer than 32 bits are held between calls, so up to 32 go in at once;
    // longer codes (only from very skewed counts) in two steps.
    let mut put = |n: u32, v: u64| {
        if n > 32 {
            put32(n - 32, v >> 32);
            put32(32, v & 0xffff_ffff);
        } else {
            put32(n, v);
        }
    };
    let split = |e: T| {
        let e: u64 = e.into();
        ((e & 63) as u32, e >> 6)
    };
    let (lr, cr) = split(packed[rlc]);
    let mut i = 0;
    while i < data.len() {
        let s = data[i];
        let (l, c) = split(packed[s as usize]);
        // Most words differ from the next: one code, no run.
        if data.get(i + 1) != Some(&s) {
            put(l, c);
            i += 1;
            continue;
        }
        let mut run = 1;
        while run < 255 && data.get(i + run + 1) == Some(&s) {
            run += 1;
        }
        if (l + lr + 8) as usize >= l as usize * run {
            for _ in 0..=run {
                put(l, c);
            }
        } else {
            put(l, c);
            put(lr, cr);
            put(8, run as u64);
        }
        i += run + 1;
    }
    Bits { out, acc, held }
}

/// Huffman-codes `data` (non-empty) in OpenEXR's format; `None` only if a
/// code would be too long (see [`lengths`]).
pub(super) fn compress(data: &[u16]) -> Option<Vec<u8>> {
    // Two interleaved counts: consecutive equal words (common) then hit
    // different counters, not one counter's store and reload in a chain.
    let mut counts = vec![[0u32; 2]; SYMBOLS];
    let pairs = data.chunks_exact(2);
    if let [v] = pairs.remainder() {
        counts[*v as usize][0] += 1;
    }
    for p in pairs {
        counts[p[0] as usize][0] += 1;
        counts[p[1] as usize][1] += 1;
    }
    let mut freq: Vec<u64> = counts.iter().map(|c| u64::from(c[0]) + u64::from(c[1])).collect();
    let first = freq.iter().position(|&f| f > 0)?;
    let rlc = freq.iter().rposition(|&f| f > 0)? + 1;
    freq[rlc] = 1;
    let len = lengths(&freq, first, rlc)?;
    let code = canonical(&len);

    let mut out = Vec::with_capacity(data.len() + 64);
    out.resize(20, 0);
    let mut bits = Bits::new(out);
    pack_table(&len, first, rlc, &mut bits);
    let (out, table_bits) = bits.finish();
    let table_len = out.len() - 20;
    // The 20 header bytes, then the table, padded to a byte.
    debug_assert_eq!(out.len() as u64, table_bits.div_ceil(8));

    // One packed entry per symbol, code << 6 | length (OpenEXR's layout):
    // one load per symbol from one table, of u32 where every code fits in
    // 26 bits (the usual case): the table is read at random, and half the
    // size stays in the core's cache.
    let bits = Bits::new(out);
    let bits = if len.iter().all(|&l| l <= 26) {
        let packed: Vec<u32> = code
            .iter()
            .zip(&len)
            .map(|(c, l)| ((c << 6) as u32) | u32::from(*l))
            .collect();
        encode(data, &packed, rlc, bits)
    } else {
        let packed: Vec<u64> = code.iter().zip(&len).map(|(c, l)| (c << 6) | u64::from(*l)).collect();
        encode(data, &packed, rlc, bits)
    };
    let data_start = 20 + table_len;
    let (mut out, total_bits) = bits.finish();
    let data_bits = total_bits - data_start as u64 * 8;
    for (k, v) in [first as u32, rlc as u32, table_len as u32, data_bits as u32, 0]
        .into_iter()
        .enumerate()
    {
        out[4 * k..4 * k + 4].copy_from_slice(&v.to_le_bytes());
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Σ f·l of an optimal code, by the textbook heap: every join adds its
    /// weight once per level below it.
    fn optimal_cost(freq: &[u64]) -> u64 {
        use std::cmp::Reverse;
        let mut heap: std::collections::BinaryHeap<Reverse<u64>> =
            freq.iter().filter(|&&f| f > 0).map(|&f| Reverse(f)).collect();
        let mut cost = 0;
        while heap.len() > 1 {
            let (Reverse(a), Reverse(b)) = (heap.pop().unwrap(), heap.pop().unwrap());
            cost += a + b;
            heap.push(Reverse(a + b));
        }
        cost
    }

    #[test]
    fn lengths_are_optimal_and_complete() {
        let mut rng = crate::rng::Rng::new(7);
        for (symbols, spread) in [(2usize, 1.0), (3, 1.0), (300, 2.0), (65_537, 6.0), (5000, 0.0)] {
            let mut freq = vec![0u64; SYMBOLS];
            for f in freq.iter_mut().take(symbols) {
                *f = 10f64.powf(spread * rng.uniform()).round().max(1.0) as u64;
            }
            let len = lengths(&freq, 0, symbols - 1).unwrap();
            let cost: u64 = freq.iter().zip(&len).map(|(f, l)| f * u64::from(*l)).sum();
            assert_eq!(cost, optimal_cost(&freq), "{symbols} symbols");
            // Kraft: a full tree, every used symbol coded.
            let kraft: f64 = len.iter().filter(|&&l| l > 0).map(|&l| 0.5f64.powi(i32::from(l))).sum();
            assert!((kraft - 1.0).abs() < 1e-12, "{symbols} symbols: Kraft sum {kraft}");
            assert!(freq.iter().zip(&len).all(|(f, l)| (*f > 0) == (*l > 0)));
        }
    }

    #[test]
    fn the_radix_sort_orders_as_a_comparison_sort() {
        let mut rng = crate::rng::Rng::new(3);
        for (n, spread) in [
            (0usize, 1.0),
            (1, 1.0),
            (2, 0.0),
            (1000, 3.0),
            (65_537, 6.0),
            (65_537, 9.5),
        ] {
            let keys: Vec<u64> = (0..n)
                .map(|i| ((10f64.powf(spread * rng.uniform()) as u64) << INDEX_BITS) | i as u64)
                .collect();
            let mut want = keys.clone();
            want.sort_unstable();
            assert_eq!(sort_by_frequency(keys), want, "{n} keys, spread {spread}");
        }
    }

    #[test]
    fn canonical_codes_are_prefix_free() {
        let len: Vec<u8> = [3u8, 3, 2, 2, 3, 3]
            .into_iter()
            .chain(std::iter::repeat_n(0, 10))
            .collect();
        let code = canonical(&len);
        let used: Vec<(u64, u8)> = code
            .iter()
            .zip(&len)
            .filter(|(_, l)| **l > 0)
            .map(|(c, l)| (*c, *l))
            .collect();
        for (i, a) in used.iter().enumerate() {
            for (j, b) in used.iter().enumerate() {
                if i != j && a.1 <= b.1 {
                    assert_ne!(b.0 >> (b.1 - a.1), a.0, "code {i} is a prefix of code {j}");
                }
            }
        }
    }
}
