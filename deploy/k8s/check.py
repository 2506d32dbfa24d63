"""Checks the Indexed Job manifest where kubectl is not at hand: it parses, and it bakes every
shard index of its completions once (the shard count in the command equals `completions`)."""
import re
import sys

import yaml

docs = list(yaml.safe_load_all(open(sys.argv[1])))
assert len(docs) == 1, f"{len(docs)} documents"
job = docs[0]
assert job["apiVersion"] == "batch/v1" and job["kind"] == "Job", job.get("kind")
spec = job["spec"]
assert spec["completionMode"] == "Indexed"
command = " ".join(spec["template"]["spec"]["containers"][0]["command"])
shards = re.search(r"--shard \$\{JOB_COMPLETION_INDEX\}/(\d+)", command)
assert shards and int(shards.group(1)) == spec["completions"], command
assert "--scene" in command and "--out" in command, command
print(f"{sys.argv[1]}: an Indexed Job of {spec['completions']} shards")
