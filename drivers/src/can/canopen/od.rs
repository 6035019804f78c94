//! An object dictionary: (index, sub-index) entries with access rights, served over SDO.
//!
//! Values are stored as their little-endian wire bytes. Reading or writing a missing index
//! aborts with 0x06020000, a missing sub-index of an existing index with 0x06090011, a write
//! to a read-only entry with 0x06010002, a write of the wrong length to a fixed-size entry
//! with 0x06070010 (CiA 301 Table 22).

use std::collections::BTreeMap;

use super::sdo::{ObjectAccess, SdoAbort};

/// Who may read or write an entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// Read-only (`ro`).
    ReadOnly,
    /// Read-write (`rw`).
    ReadWrite,
    /// Write-only (`wo`).
    WriteOnly,
}

/// One entry's value and rules.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Entry {
    /// Access rights.
    pub access: Access,
    /// The value as wire bytes.
    pub value: Vec<u8>,
    /// Whether writes may change the length (strings, domains).
    pub variable_len: bool,
}

/// An object dictionary.
#[derive(Debug, Clone, Default)]
pub struct ObjectDictionary {
    entries: BTreeMap<(u16, u8), Entry>,
}

impl ObjectDictionary {
    /// An empty dictionary.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds or replaces a fixed-size entry.
    pub fn insert(&mut self, index: u16, sub: u8, access: Access, value: impl Into<Vec<u8>>) {
        let value = value.into();
        self.entries.insert(
            (index, sub),
            Entry {
                access,
                value,
                variable_len: false,
            },
        );
    }

    /// Adds or replaces a variable-length entry (VISIBLE_STRING, DOMAIN).
    pub fn insert_var(&mut self, index: u16, sub: u8, access: Access, value: impl Into<Vec<u8>>) {
        let value = value.into();
        self.entries.insert(
            (index, sub),
            Entry {
                access,
                value,
                variable_len: true,
            },
        );
    }

    /// The entry at `index`:`sub`.
    pub fn get(&self, index: u16, sub: u8) -> Option<&Entry> {
        self.entries.get(&(index, sub))
    }

    /// Sets a value regardless of access rights (the device's own updates).
    pub fn set(&mut self, index: u16, sub: u8, value: impl Into<Vec<u8>>) {
        if let Some(entry) = self.entries.get_mut(&(index, sub)) {
            entry.value = value.into();
        }
    }

    /// Every entry, in (index, sub-index) order.
    pub fn entries(&self) -> impl Iterator<Item = ((u16, u8), &Entry)> {
        self.entries.iter().map(|(k, e)| (*k, e))
    }

    /// Whether any sub-index of `index` exists.
    pub fn has_index(&self, index: u16) -> bool {
        self.entries
            .range((index, 0)..=(index, u8::MAX))
            .next()
            .is_some()
    }

    fn lookup(&self, index: u16, sub: u8) -> Result<&Entry, SdoAbort> {
        self.entries
            .get(&(index, sub))
            .ok_or(if self.has_index(index) {
                SdoAbort::SUB_INDEX_DOES_NOT_EXIST
            } else {
                SdoAbort::OBJECT_DOES_NOT_EXIST
            })
    }

    /// Checks that `data` may be written to `index`:`sub`, without writing it.
    pub fn check_write(&self, index: u16, sub: u8, data: &[u8]) -> Result<(), SdoAbort> {
        let entry = self.lookup(index, sub)?;
        if entry.access == Access::ReadOnly {
            return Err(SdoAbort::READ_ONLY);
        }
        if !entry.variable_len && entry.value.len() != data.len() {
            return Err(SdoAbort::LENGTH_MISMATCH);
        }
        Ok(())
    }
}

impl ObjectAccess for ObjectDictionary {
    fn read(&mut self, index: u16, sub: u8) -> Result<Vec<u8>, SdoAbort> {
        let entry = self.lookup(index, sub)?;
        if entry.access == Access::WriteOnly {
            return Err(SdoAbort::WRITE_ONLY);
        }
        Ok(entry.value.clone())
    }

    fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), SdoAbort> {
        self.check_write(index, sub, data)?;
        self.set(index, sub, data);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn access_existence_and_length_give_their_abort_codes() {
        let mut od = ObjectDictionary::new();
        od.insert(0x1000, 0, Access::ReadOnly, 0u32.to_le_bytes());
        od.insert(0x1017, 0, Access::ReadWrite, 100u16.to_le_bytes());
        od.insert_var(0x2000, 0, Access::ReadWrite, b"SB-1".to_vec());
        od.insert(0x2201, 0, Access::WriteOnly, 0u32.to_le_bytes());
        assert_eq!(od.read(0x1000, 0), Ok(vec![0; 4]));
        assert_eq!(od.read(0x3000, 0), Err(SdoAbort::OBJECT_DOES_NOT_EXIST));
        assert_eq!(od.read(0x1000, 1), Err(SdoAbort::SUB_INDEX_DOES_NOT_EXIST));
        assert_eq!(od.write(0x1000, 0, &[0; 4]), Err(SdoAbort::READ_ONLY));
        assert_eq!(od.read(0x2201, 0), Err(SdoAbort::WRITE_ONLY));
        assert_eq!(od.write(0x1017, 0, &[1]), Err(SdoAbort::LENGTH_MISMATCH));
        od.write(0x1017, 0, &[200, 0]).unwrap();
        od.write(0x2000, 0, b"SB-0042").unwrap();
        assert_eq!(od.read(0x2000, 0), Ok(b"SB-0042".to_vec()));
        assert_eq!(od.get(0x1017, 0).unwrap().value, [200, 0]);
    }
}
