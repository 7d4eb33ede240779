//! Re-reading an artifact and recomputing its digests.

use super::digest::file_digest;
use super::{AnyArray, ArtifactReader, artifact_digest};

impl ArtifactReader {
    /// Re-reads every array and file and recomputes every digest. Returns what does not match.
    pub fn verify(&self) -> Vec<String> {
        let mut problems = Vec::new();
        for (name, rec) in &self.provenance.arrays {
            let attrs = match self.array_attrs(name) {
                Ok(a) => a,
                Err(e) => {
                    problems.push(e.to_string());
                    continue;
                }
            };
            let d = AnyArray::read(self, name).map(|a| a.digest(name, &rec.dims, &attrs));
            match d {
                Ok(d) if d == rec.digest => {}
                Ok(d) => problems.push(format!(
                    "array `{name}` digest {} does not match recorded {}",
                    d.short(),
                    rec.digest.short()
                )),
                Err(e) => problems.push(e.to_string()),
            }
        }
        for (name, rec) in &self.provenance.files {
            match self.file(name) {
                Ok(b) if file_digest(name, &b) == *rec => {}
                Ok(_) => problems.push(format!("file `{name}` does not match its recorded digest")),
                Err(e) => problems.push(e.to_string()),
            }
        }
        let d = artifact_digest(&self.attrs, &self.provenance.arrays, &self.provenance.files);
        if d != self.provenance.digest {
            problems.push(format!(
                "content digest {} does not match recorded {}",
                d.short(),
                self.provenance.digest.short()
            ));
        }
        problems
    }
}
