//! The deployment files: every Kubernetes manifest parses and has what the
//! design needs (a StatefulSet master with a volume claim and gRPC probes, a
//! scalable worker Deployment, the token from a Secret, resource requests);
//! the compose file names the services, volume, secret and port; the Slurm
//! script is valid bash.

use serde_yaml::Value;

fn deploy(path: &str) -> std::path::PathBuf {
    e2e::repo().join("deploy").join(path)
}

fn documents(file: &str) -> Vec<Value> {
    let text = std::fs::read_to_string(deploy(file)).unwrap();
    serde_yaml::Deserializer::from_str(&text)
        .map(|d| serde::Deserialize::deserialize(d).unwrap_or_else(|e| panic!("{file}: {e}")))
        .collect()
}

fn s<'a>(v: &'a Value, path: &[&str]) -> &'a Value {
    path.iter().fold(v, |v, k| {
        v.get(*k)
            .unwrap_or_else(|| panic!("missing {k} in {path:?}"))
    })
}

#[test]
fn every_kubernetes_manifest_parses_with_kind_name_and_namespace() {
    let mut kinds = Vec::new();
    for entry in std::fs::read_dir(deploy("k8s")).unwrap() {
        let p = entry.unwrap().path();
        if p.extension().is_some_and(|e| e == "yaml") {
            for d in documents(&format!("k8s/{}", p.file_name().unwrap().to_string_lossy())) {
                assert!(d.get("apiVersion").is_some(), "{}: apiVersion", p.display());
                let kind = s(&d, &["kind"]).as_str().unwrap().to_string();
                assert!(s(&d, &["metadata", "name"]).is_string());
                if kind != "Namespace" {
                    assert_eq!(
                        s(&d, &["metadata", "namespace"]).as_str(),
                        Some("mbhyperneat"),
                        "{kind}"
                    );
                }
                kinds.push(kind);
            }
        }
    }
    kinds.sort();
    assert_eq!(
        kinds,
        [
            "Deployment",
            "Namespace",
            "Secret",
            "Service",
            "StatefulSet"
        ]
    );
}

#[test]
fn the_master_is_a_stateful_set_with_storage_probes_and_the_token() {
    let docs = documents("k8s/master.yaml");
    let sts = docs.iter().find(|d| d["kind"] == "StatefulSet").unwrap();
    assert_eq!(s(sts, &["spec", "replicas"]).as_u64(), Some(1));
    let claim = &s(sts, &["spec", "volumeClaimTemplates"])[0];
    assert_eq!(s(claim, &["metadata", "name"]).as_str(), Some("data"));
    let c = &s(sts, &["spec", "template", "spec", "containers"])[0];
    for probe in ["readinessProbe", "livenessProbe"] {
        assert_eq!(
            s(c, &[probe, "grpc", "port"]).as_u64(),
            Some(50051),
            "{probe}"
        );
    }
    assert!(s(c, &["resources", "requests", "cpu"]).is_string());
    let args: Vec<&str> = s(c, &["args"])
        .as_sequence()
        .unwrap()
        .iter()
        .map(|a| a.as_str().unwrap())
        .collect();
    assert_eq!(&args[..2], ["master", "serve"]);
    assert!(args.windows(2).any(|w| w == ["--db", "/data/mbh.sqlite"]));
    assert!(
        args.windows(2)
            .any(|w| w == ["--token-file", "/etc/mbh/token"])
    );
    let vols = s(sts, &["spec", "template", "spec", "volumes"])
        .as_sequence()
        .unwrap();
    assert!(
        vols.iter()
            .any(|v| v["secret"]["secretName"] == "mbh-token")
    );
    let svc = docs.iter().find(|d| d["kind"] == "Service").unwrap();
    assert_eq!(s(svc, &["spec", "ports"])[0]["port"].as_u64(), Some(50051));
}

#[test]
fn workers_are_a_scalable_deployment_pointed_at_the_master() {
    let d = &documents("k8s/worker.yaml")[0];
    assert_eq!(d["kind"], "Deployment");
    assert!(s(d, &["spec", "replicas"]).as_u64().unwrap() >= 1);
    let c = &s(d, &["spec", "template", "spec", "containers"])[0];
    let args: Vec<&str> = s(c, &["args"])
        .as_sequence()
        .unwrap()
        .iter()
        .map(|a| a.as_str().unwrap())
        .collect();
    assert_eq!(
        &args[..3],
        [
            "worker",
            "connect",
            "http://mbh-master.mbhyperneat.svc:50051"
        ]
    );
    assert!(args.contains(&"--token-file"));
    assert!(s(c, &["resources", "requests", "cpu"]).is_string());
    assert!(
        s(
            d,
            &["spec", "template", "spec", "terminationGracePeriodSeconds"]
        )
        .as_u64()
        .unwrap()
            >= 60
    );
}

#[test]
fn the_compose_file_has_master_workers_volume_secret_and_port() {
    let d = &documents("docker-compose.yml")[0];
    let services = s(d, &["services"]);
    let m = s(services, &["master"]);
    assert!(s(m, &["ports"])[0].as_str().unwrap().ends_with(":50051"));
    assert_eq!(s(m, &["volumes"])[0].as_str(), Some("mbh-data:/data"));
    assert_eq!(s(m, &["secrets"])[0].as_str(), Some("mbh_token"));
    assert!(
        s(m, &["healthcheck", "test"])
            .as_sequence()
            .unwrap()
            .iter()
            .any(|x| x == "health")
    );
    let w = s(services, &["worker"]);
    assert!(
        w.get("deploy").is_none(),
        "scale with --scale (docker-compose v1 ignores deploy.replicas)"
    );
    assert_eq!(s(w, &["command"])[2].as_str(), Some("http://master:50051"));
    assert!(s(d, &["volumes"]).get("mbh-data").is_some());
    assert!(s(d, &["secrets", "mbh_token", "file"]).is_string());
}

#[test]
fn the_slurm_script_is_valid_bash() {
    let o = std::process::Command::new("bash")
        .arg("-n")
        .arg(deploy("slurm/mbh.sbatch"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = std::process::Command::new("bash")
        .arg("-n")
        .arg(deploy("test-compose.sh"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}
