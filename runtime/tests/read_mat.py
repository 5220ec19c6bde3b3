#!/usr/bin/env python3
"""Reads a Dymola/OpenModelica "binTrans" MAT v4 result file with scipy.io.loadmat and prints
it as JSON: the Aclass strings, every signal's name, description and dataInfo column, and its
values (a trajectory from data_2, or the [start, stop] pair from data_1). Numbers are printed
as repr() strings so the Rust test can compare them bit for bit.

Usage: python3 read_mat.py FILE
Exits non-zero (ImportError, KeyError, ...) if scipy is missing or the file is malformed.
"""
import json
import sys

import scipy.io


def strings(matrix, transposed):
    """Decodes a char matrix loaded with chars_as_strings=False into a list of strings."""
    rows = matrix.T if transposed else matrix
    return ["".join(row).rstrip("\x00 ") for row in rows]


def main():
    mat = scipy.io.loadmat(sys.argv[1], chars_as_strings=False)
    aclass = strings(mat["Aclass"], transposed=False)
    trans = aclass[3] == "binTrans"
    names = strings(mat["name"], transposed=trans)
    descriptions = strings(mat["description"], transposed=trans)
    info = mat["dataInfo"] if trans else mat["dataInfo"].T
    data = {1: mat["data_1"], 2: mat["data_2"]}
    if not trans:
        data = {k: v.T for k, v in data.items()}
    signals = []
    for j, name in enumerate(names):
        block, index = int(info[0, j]), int(info[1, j])
        source = data[2 if block == 0 else block]
        sign = -1.0 if index < 0 else 1.0
        values = [repr(sign * float(v)) for v in source[abs(index) - 1, :]]
        signals.append(
            {
                "name": name,
                "description": descriptions[j],
                "dataInfo": [int(x) for x in info[:, j]],
                "values": values,
            }
        )
    shapes = {k: list(mat[k].shape) for k in ("name", "dataInfo", "data_1", "data_2")}
    print(json.dumps({"aclass": aclass, "shapes": shapes, "signals": signals}))


if __name__ == "__main__":
    main()
