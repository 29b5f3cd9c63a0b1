//! Which runs of a sweep a shard takes ([`Shard`], `--shard K/M`) and which a sweep keeps on
//! disk ([`KeepRuns`], `--keep-runs`).

/// Which runs a shard takes: `K/M` runs K, K + M, K + 2M, ...
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shard {
    /// K, 0-based.
    pub index: usize,
    /// M.
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (k, m) = s
            .split_once('/')
            .ok_or_else(|| format!("`{s}`: expected K/M, e.g. 0/4"))?;
        let (index, count): (usize, usize) = (
            k.parse().map_err(|_| format!("`{s}`: K is not a number"))?,
            m.parse().map_err(|_| format!("`{s}`: M is not a number"))?,
        );
        if count == 0 || index >= count {
            return Err(format!("`{s}`: need 0 <= K < M"));
        }
        Ok(Self { index, count })
    }
}

/// Which runs a sweep keeps on disk (`--keep-runs`): `all`, or indices and ranges (`0,3,10-19`).
#[derive(Debug, Clone, PartialEq)]
pub enum KeepRuns {
    /// Every run.
    All,
    /// These (inclusive ranges of run indices).
    Some(Vec<(usize, usize)>),
}

impl KeepRuns {
    /// True if run `index` is kept.
    pub fn keeps(&self, index: usize) -> bool {
        match self {
            Self::All => true,
            Self::Some(ranges) => ranges.iter().any(|&(a, b)| (a..=b).contains(&index)),
        }
    }
}

impl std::str::FromStr for KeepRuns {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "all" {
            return Ok(Self::All);
        }
        let index = |x: &str| {
            x.trim()
                .parse::<usize>()
                .map_err(|_| format!("`{s}`: `{x}` is not a run index (all, or e.g. 0,3,10-19)"))
        };
        s.split(',')
            .map(|part| match part.split_once('-') {
                Some((a, b)) => {
                    let (a, b) = (index(a)?, index(b)?);
                    if a > b {
                        return Err(format!("`{s}`: the range {a}-{b} is empty"));
                    }
                    Ok((a, b))
                }
                None => index(part).map(|i| (i, i)),
            })
            .collect::<Result<_, _>>()
            .map(Self::Some)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_are_parsed_and_checked() {
        assert_eq!("1/4".parse::<Shard>(), Ok(Shard { index: 1, count: 4 }));
        assert!("4/4".parse::<Shard>().is_err());
        assert!("1-4".parse::<Shard>().is_err());
    }
}
