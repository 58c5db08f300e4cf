//! `master stats FILE.csv`: the paper's tests on anyone's data, checked
//! against scipy's values for the same samples.

use e2e::*;

#[test]
fn master_stats_prints_the_tests_as_json() {
    let dir = TempDir::new("stats");
    let csv = dir.join("data.csv");
    let mut text = String::from("group,value\n");
    for v in [19, 22, 16, 29, 24] {
        text += &format!("males,{v}\n");
    }
    for v in [20, 11, 17, 12] {
        text += &format!("females,{v}\n");
    }
    std::fs::write(&csv, text).unwrap();
    let o = run("master", &["stats", csv.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let pair = &v["pairwise"][0];
    assert_eq!(pair["u"], 17.0);
    assert_eq!(pair["exact"], true);
    // scipy.stats.mannwhitneyu(males, females): p = 0.1111111111111111.
    assert!((pair["p"].as_f64().unwrap() - 0.1111111111111111).abs() < 1e-12);
    assert_eq!(v["kruskal_wallis"]["df"], 1);
    std::fs::write(&csv, "a,1\nb,oops\n").unwrap();
    let o = run("master", &["stats", csv.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("line 2: \"oops\" is not a number"));
}
