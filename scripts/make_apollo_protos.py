"""Regenerate lattune's Python modules for Apollo's messages from Apollo's ``.proto`` files.

The generated modules are committed (``core/lattune_core/io/apollo/proto/``, with Apollo's
licence) so that installing lattune needs no protoc: ``grpcio-tools`` is a large compiled
package that only this script needs. protoc writes imports as ``from modules.x import y_pb2``
(the proto tree's root); they are rewritten to live under ``lattune_core.io.apollo.proto``,
so no top-level ``modules`` package is installed. The gencode is protobuf 5's, the major
version ``cyber_record`` (the record reader) accepts.

    python scripts/make_apollo_protos.py [--source ../shared/data/apollo/proto]
"""

from __future__ import annotations

import argparse
import re
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "core" / "lattune_core" / "io" / "apollo" / "proto"
PACKAGE = "lattune_core.io.apollo.proto"


def main() -> None:
    from grpc_tools import protoc  # only here: generating the modules, not using them

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", type=Path, default=ROOT.parent / "shared/data/apollo/proto")
    args = parser.parse_args()
    source = args.source.resolve()
    protos = sorted(str(p.relative_to(source)) for p in source.rglob("*.proto"))
    if OUT.exists():
        shutil.rmtree(OUT)
    OUT.mkdir(parents=True)
    if protoc.main(["protoc", f"-I{source}", f"--python_out={OUT}", *protos]) != 0:
        raise SystemExit("protoc failed")
    for folder in [OUT, *(p for p in OUT.rglob("*") if p.is_dir())]:
        (folder / "__init__.py").write_text('"""Generated from Apollo\'s .proto files."""\n')
    for module in OUT.rglob("*_pb2.py"):
        text = module.read_text()
        text = re.sub(r"^from modules\.", f"from {PACKAGE}.modules.", text, flags=re.M)
        module.write_text(text)
    shutil.copy(source.parent / "LICENSE.apollo.Apache-2.0", OUT / "LICENSE.apollo.Apache-2.0")
    print(f"{len(protos)} .proto files -> {OUT.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
