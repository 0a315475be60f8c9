"""The Kubernetes Indexed Job and the Slurm array script in deploy/ really shard a run: their
shell steps, run here with the environment those schedulers set, produce shards that
`synth merge` combines into the bytes of a single run; a retried pod or task resumes."""

import filecmp
import os
import pathlib
import subprocess

import yaml

from conftest import REPO, synth_bin

RUN = {"N": "7", "SEED": "4", "CATEGORY": "table", "EXTRA_ARGS": "--size 64x48"}


def env_with_synth(extra):
    path = os.path.dirname(synth_bin()) + os.pathsep + os.environ["PATH"]
    return {**os.environ, "PATH": path, "NODEVICE_SELECT": "1", **RUN, **extra}


def same_tree(a: pathlib.Path, b: pathlib.Path):
    files_a = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert files_a == files_b
    _, mismatch, errors = filecmp.cmpfiles(a, b, [str(p) for p in files_a], shallow=False)
    assert not mismatch and not errors, mismatch or errors


def test_indexed_job_and_slurm_array_shard_and_merge(synth, tmp_path):
    single = tmp_path / "single"
    synth("generate", "--category", "table", "--n", "7", "--seed", "4", "--size", "64x48",
          "--out", single, "--quiet")

    job = yaml.safe_load((REPO / "deploy/kubernetes/synth-indexed-job.yaml").read_text())
    pod = job["spec"]["template"]["spec"]["containers"][0]
    script = pod["args"][0]
    k8s_root = tmp_path / "k8s"
    for index in range(3):
        env = env_with_synth({"ROOT": str(k8s_root), "SHARDS": "3", "JOB_COMPLETION_INDEX": str(index)})
        subprocess.run(["/bin/sh", "-c", script], env=env, check=True)
    # A retried pod finds its manifest and resumes (here: nothing left to do).
    env = env_with_synth({"ROOT": str(k8s_root), "SHARDS": "3", "JOB_COMPLETION_INDEX": "1"})
    subprocess.run(["/bin/sh", "-c", script], env=env, check=True)
    synth("merge", "--quiet", "--out", tmp_path / "k8s-merged", *sorted(k8s_root.iterdir()))
    same_tree(single, tmp_path / "k8s-merged")

    slurm_root = tmp_path / "slurm"
    for task in range(1, 4):  # an array declared as --array=1-3
        env = env_with_synth({
            "ROOT": str(slurm_root),
            "SLURM_ARRAY_TASK_ID": str(task),
            "SLURM_ARRAY_TASK_MIN": "1",
            "SLURM_ARRAY_TASK_COUNT": "3",
        })
        subprocess.run(["bash", str(REPO / "deploy/slurm/synth-array.sh")], env=env, check=True)
    synth("merge", "--quiet", "--out", tmp_path / "slurm-merged", *sorted(slurm_root.iterdir()))
    same_tree(single, tmp_path / "slurm-merged")
