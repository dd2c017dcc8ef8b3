"""`models:/` references are parsed in one place: names, versions, aliases, and one-line errors."""

import pytest

from tasks.tracking import ModelReferenceError, RegistryRef, parse_registry_ref


@pytest.mark.parametrize("ref, parsed", [
    ("models:/adaptigraph-rope-ours/3", RegistryRef("adaptigraph-rope-ours", version="3")),
    ("models:/adaptigraph-rope-ours@champion", RegistryRef("adaptigraph-rope-ours", alias="champion")),
    ("runs:/0123abcd/model", None),
    ("models/rope-ours.pt", None),
])
def test_references_parse_into_name_and_version_or_alias(ref, parsed):
    assert parse_registry_ref(ref) == parsed


@pytest.mark.parametrize("ref", ["models:/", "models:/adaptigraph-rope-ours", "models:/@newest", "models:/name/"])
def test_a_malformed_registry_reference_is_one_line_naming_it(ref):
    with pytest.raises(ModelReferenceError, match="expected models:/NAME/VERSION or models:/NAME@ALIAS") as info:
        parse_registry_ref(ref)
    assert repr(ref) in str(info.value) and "\n" not in str(info.value)
