import app.controller


def test_public_names_are_exported_and_sorted():
    names = app.controller.__all__
    assert names == sorted(names)
    assert all(hasattr(app.controller, name) for name in names)
    for contract in ("ControllerStage", "ControllerCache", "FileControllerCache", "motional_verification",
                     "run_in_sandbox", "load_case_library", "syntax_verification", "drive_plan"):
        assert contract in names


def test_the_sandbox_driver_and_model_use_the_standard_library_only():
    """Both run in `python -I -S`, where nothing but the standard library exists."""
    import ast
    import sys
    from pathlib import Path

    import app.robot

    for path in (Path(app.controller.__file__).parent / "_driver.py", app.robot.UNICYCLE_MODULE, app.robot.REFERENCE_CONTROLLER):
        name = path.name
        tree = ast.parse(path.read_text())
        imported = {alias.name.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
        imported |= {node.module.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
        assert imported <= set(sys.stdlib_module_names), (name, imported - set(sys.stdlib_module_names))
