//! Regression tests of what the fuzz harness (`fuzz_readers`) found, each with its minimal
//! input: errors that named the file but neither a line nor a field, or named the wrong
//! file, and a CSV cut mid-row.

mod fuzzing;

use std::path::Path;

use fuzzing::{scratch, shape};
use loopcal_core::io::data::{self, Columns};
use loopcal_core::io::units::Units;
use loopcal_core::io::{mechanism, plan, setup, targets, urdf};
use loopcal_core::loops::registry;
use loopcal_core::model::JointType;
use loopcal_core::Error;

/// `r`'s error, which must have the harness's shape and name `line` (and `field`).
fn refused<T>(r: Result<T, Error>, file: &Path, line: Option<usize>, field: Option<&str>, needle: &str) -> String {
    let Err(e) = r else {
        panic!("accepted, expected a refusal mentioning {needle:?}")
    };
    shape::check(&e, &[file.to_path_buf()]).unwrap();
    let loc = e.location();
    let text = e.to_string();
    assert_eq!(loc.line, line, "{text}");
    assert_eq!(loc.field.as_deref(), field, "{text}");
    assert!(text.contains(needle), "{text}");
    text
}

/// Columns of a two-joint position campaign.
fn position_columns() -> Columns {
    Columns {
        joints: vec!["q1".into(), "q2".into()],
        joint_types: vec![JointType::Revolute; 2],
        markers: vec![1],
        blocks: vec![("position".into(), registry::find("position").unwrap())],
        mixed: false,
        dirs: Vec::new(),
    }
}

#[test]
fn a_mechanism_file_with_a_byte_that_is_not_utf8_names_its_line() {
    let dir = scratch::dir("reg-mechanism");
    let path = scratch::write(&dir, "m.toml", b"[mechanism]\nspace = \"spatial\"\nlinks = 2\xff\n");
    refused(mechanism::load(&path), &path, Some(3), None, "not UTF-8");
}

#[test]
fn a_urdf_with_a_byte_that_is_not_utf8_names_its_line() {
    let dir = scratch::dir("reg-urdf-utf8");
    let path = scratch::write(&dir, "r.urdf", b"<robot name=\"r\">\n<link name=\"a\xc3\"/>\n</robot>\n");
    refused(urdf::load_chain(&path, "a", "b"), &path, Some(2), None, "not UTF-8");
}

#[test]
fn a_urdf_syntax_error_that_only_urdf_rs_sees_names_its_element() {
    // An attribute name that is not an XML name: the tag scanner passes it, the XML parser
    // does not (and its own position, `1:48`, is not a line of the file).
    let xml = "<robot name=\"r\">\n  <link name=\"a\"/>\n  <link name=\"b\" 1x=\"2\"/>\n</robot>\n";
    let path = Path::new("r.urdf");
    refused(
        urdf::parse_chain(xml, path, "a", "b"),
        path,
        Some(3),
        Some("link `b`"),
        "not a valid URDF document",
    );
}

#[test]
fn a_urdf_element_that_urdf_rs_refuses_without_a_position_is_named() {
    let xml = "<robot name=\"r\">\n  <link name=\"a\"/>\n  <link name=\"b\">\n    <visual><geometry><cube/></geometry></visual>\n  </link>\n</robot>\n";
    let path = Path::new("r.urdf");
    refused(
        urdf::parse_chain(xml, path, "a", "b"),
        path,
        Some(3),
        Some("link `b`"),
        "unknown variant `cube`",
    );
}

#[test]
fn a_setup_naming_a_urdf_that_is_not_there_names_its_field() {
    let dir = scratch::dir("reg-setup-urdf");
    let text = "[robot]\nurdf = \"missing.urdf\"\nbase_link = \"a\"\ntip_link = \"b\"\n\n[measurement]\nkind = \"position\"\nsigma = 1e-5\ndata = \"d.csv\"\n";
    let path = scratch::write(&dir, "setup.toml", text.as_bytes());
    refused(setup::load(&path), &path, None, Some("robot.urdf"), "missing.urdf");
}

#[test]
fn an_empty_csv_names_line_1() {
    let path = Path::new("empty.csv");
    refused(
        data::parse("", path, &position_columns(), &Units::default()),
        path,
        Some(1),
        None,
        "empty",
    );
}

#[test]
fn a_csv_with_only_a_header_names_line_2() {
    let path = Path::new("header.csv");
    let text = "q1,q2,x,y,z\n";
    refused(
        data::parse(text, path, &position_columns(), &Units::default()),
        path,
        Some(2),
        None,
        "no data rows",
    );
    let s = setup::parse(
        &String::from_utf8(scratch::read("examples/puma560/setup.toml")).unwrap(),
        &scratch::repo("examples/puma560/setup.toml"),
    )
    .unwrap();
    let dir = scratch::dir("reg-header");
    let c = scratch::write(&dir, "c.csv", b"q1,q2,q3,q4,q5,q6\n");
    refused(plan::read_candidates(&c, &s), &c, Some(2), None, "no candidate rows");
    let t = scratch::write(&dir, "t.csv", b"x,y,z\n");
    refused(targets::read_targets(&t, &s), &t, Some(2), None, "no target rows");
}

#[test]
fn a_csv_cut_mid_row_names_its_last_line() {
    let path = Path::new("cut.csv");
    let text = "q1,q2,x,y,z\n0.1,0.2,1,2,3\n0.3,0.4,1";
    let e = refused(
        data::parse(text, path, &position_columns(), &Units::default()),
        path,
        Some(3),
        None,
        "cut short",
    );
    assert!(e.contains("3 fields") && e.contains("has 5"), "{e}");
    // In a mixed campaign too (its rows are split by block first).
    let mut cols = position_columns();
    cols.blocks.push(("pose".into(), registry::find("pose").unwrap()));
    cols.mixed = true;
    let text = "block,q1,q2,x,y,z\nposition,0.1,0.2,1,2,3\nposition,0.3,0.4,1";
    refused(data::parse(text, path, &cols, &Units::default()), path, Some(3), None, "cut short");
}

#[test]
fn a_stray_quote_is_reported_on_one_line() {
    // The `"` opens a quoted cell that runs to the end of the file; the message quoted it
    // whole, over several lines.
    let path = Path::new("quote.csv");
    let text = "q1,q2,x,y,z\n0.1,0.2,1,2,\"3\n0.3,0.4,1,2,3\n0.5,0.6,1,2,3\n";
    let e = refused(
        data::parse(text, path, &position_columns(), &Units::default()),
        path,
        Some(2),
        Some("z"),
        "unmatched",
    );
    assert!(e.contains("over 3 lines"), "{e}");
    let dir = scratch::dir("reg-quote");
    let s = setup::parse(
        &String::from_utf8(scratch::read("examples/puma560/setup.toml")).unwrap(),
        &scratch::repo("examples/puma560/setup.toml"),
    )
    .unwrap();
    let c = scratch::write(&dir, "c.csv", b"q1,q2,q3,q4,q5,q6\n0,0,0,0,0,\"0\n0,0,0,0,0,0\n");
    refused(plan::read_candidates(&c, &s), &c, Some(2), Some("q6"), "unmatched");
    let t = scratch::write(&dir, "t.csv", b"x,y,z\n0,0,\"0\n1,1,1\n");
    refused(targets::read_targets(&t, &s), &t, Some(2), Some("z"), "unmatched");
    // A column name over two lines is refused at the header.
    let text = "q1,q2,x,y,\"z\nq3\"\n0.1,0.2,1,2,3\n";
    refused(
        data::parse(text, path, &position_columns(), &Units::default()),
        path,
        Some(1),
        None,
        "spans lines",
    );
}

/// Candidate and target CSVs get the measurement data's header checks: a column named
/// twice, `;` separators and a comment line are refused at line 1 instead of reading the
/// first of two columns or reporting a missing `q1`.
#[test]
fn candidate_and_target_headers_are_checked_like_the_data() {
    let s = setup::parse(
        &String::from_utf8(scratch::read("examples/puma560/setup.toml")).unwrap(),
        &scratch::repo("examples/puma560/setup.toml"),
    )
    .unwrap();
    let dir = scratch::dir("reg-candidate-headers");
    let c = scratch::write(&dir, "c.csv", b"q1,q2,q3,q4,q5,q6,q1\n0,0,0,0,0,0,1\n");
    refused(plan::read_candidates(&c, &s), &c, Some(1), Some("q1"), "appears twice");
    let c = scratch::write(&dir, "c2.csv", b"q1;q2;q3;q4;q5;q6\n0;0;0;0;0;0\n");
    refused(plan::read_candidates(&c, &s), &c, Some(1), None, "`;`");
    let t = scratch::write(&dir, "t.csv", b"x,y,z,x\n0.5,0,0.5,0.6\n");
    refused(targets::read_targets(&t, &s), &t, Some(1), Some("x"), "appears twice");
    let t = scratch::write(&dir, "t2.csv", b"# targets\nx,y,z\n0.5,0,0.5\n");
    refused(targets::read_targets(&t, &s), &t, Some(1), None, "comment lines");
}
