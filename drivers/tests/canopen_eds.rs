//! `docs/strapcal-block.eds` against the simulated node's object dictionary: every object the
//! EDS lists exists in the node with the same access, size and (where fixed) value, and every
//! object of the node is in the EDS.

use std::collections::BTreeMap;

use strapcal_drivers::SerialNumber;
use strapcal_drivers::can::canopen::od::Access;
use strapcal_drivers::mock::canopen_node::CanopenBlock;
use strapcal_drivers::mock::{BlockSpec, SimDevice};

const NODE: u8 = 5;

/// Sections of an INI file: name → (key → value).
fn parse_ini(text: &str) -> BTreeMap<String, BTreeMap<String, String>> {
    let mut sections = BTreeMap::new();
    let mut current = String::new();
    for line in text.lines().map(str::trim) {
        if line.is_empty() || line.starts_with(';') {
            continue;
        }
        if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            current = name.to_owned();
            sections
                .entry(current.clone())
                .or_insert_with(BTreeMap::new);
        } else if let Some((key, value)) = line.split_once('=') {
            let section = sections.get_mut(&current).expect("key before any section");
            section.insert(key.to_owned(), value.to_owned());
        } else {
            panic!("not an INI line: {line:?}");
        }
    }
    sections
}

fn number(text: &str) -> u64 {
    let text = text.replace("$NODEID+", "");
    match text.strip_prefix("0x") {
        Some(hex) => u64::from_str_radix(hex, 16).unwrap(),
        None => text.parse().unwrap(),
    }
}

#[test]
fn the_eds_describes_the_simulated_node() {
    let eds = parse_ini(include_str!("../../docs/strapcal-block.eds"));
    let spec = BlockSpec::random(1, SerialNumber::parse("EDS-1").unwrap());
    let block = CanopenBlock::new(SimDevice::new(spec), NODE);
    let od = block.dictionary();

    let mut listed = Vec::new();
    for list in ["MandatoryObjects", "OptionalObjects", "ManufacturerObjects"] {
        let section = &eds[list];
        let count: usize = section["SupportedObjects"].parse().unwrap();
        for i in 1..=count {
            listed.push(number(&section[&i.to_string()]) as u16);
        }
        assert_eq!(section.len(), count + 1, "{list}");
    }
    assert_eq!(eds["DeviceInfo"]["NrOfTXPDO"], "4");

    let mut described = Vec::new();
    for &index in &listed {
        let object = &eds[&format!("{index:04X}")];
        let subs: Vec<(u8, &BTreeMap<String, String>)> = if object["ObjectType"] == "0x7" {
            vec![(0, object)]
        } else {
            let n: usize = object["SubNumber"].parse().unwrap();
            let found: Vec<_> = (0..=255u8)
                .filter_map(|s| eds.get(&format!("{index:04X}sub{s:X}")).map(|v| (s, v)))
                .collect();
            assert_eq!(found.len(), n, "0x{index:04X} SubNumber");
            found
        };
        for (sub, var) in subs {
            let what = format!("0x{index:04X}:{sub}");
            let entry = od
                .get(index, sub)
                .unwrap_or_else(|| panic!("{what} is not in the node"));
            let access = match var["AccessType"].as_str() {
                "ro" | "const" => Access::ReadOnly,
                "rw" => Access::ReadWrite,
                "wo" => Access::WriteOnly,
                other => panic!("{what}: access {other}"),
            };
            assert_eq!(entry.access, access, "{what}");
            let size = match var["DataType"].as_str() {
                "0x0005" => Some(1),
                "0x0003" | "0x0006" => Some(2),
                "0x0008" => Some(4),
                "0x0007" => Some(4),
                "0x0010" => Some(3),
                "0x0011" => Some(8),
                "0x0009" | "0x000F" => None,
                other => panic!("{what}: data type {other}"),
            };
            assert_eq!(
                size.is_none(),
                entry.variable_len || var["DataType"] == "0x000F",
                "{what}"
            );
            if let Some(size) = size {
                assert_eq!(entry.value.len(), size, "{what} size");
                let per_block = (index, sub) == (0x1018, 4) || var["DataType"] == "0x0011";
                if !per_block && entry.access != Access::WriteOnly {
                    let mut value = [0u8; 8];
                    value[..size].copy_from_slice(&entry.value);
                    let mut expected = number(&var["DefaultValue"]);
                    if var["DefaultValue"].starts_with("$NODEID") {
                        expected += u64::from(NODE);
                    }
                    assert_eq!(u64::from_le_bytes(value), expected, "{what} default");
                }
            }
            assert_eq!(
                var["PDOMapping"] == "1",
                matches!(index, 0x2300 | 0x2313)
                    || (matches!(index, 0x2301 | 0x2310..=0x2312) && sub > 0),
                "{what}"
            );
            described.push((index, sub));
        }
    }
    let in_node: Vec<(u16, u8)> = od.entries().map(|(key, _)| key).collect();
    assert_eq!(
        described.len(),
        in_node.len(),
        "objects in the EDS vs the node"
    );
    described.sort();
    assert_eq!(described, in_node);
}
