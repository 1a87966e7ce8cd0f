"""`t3 api-key ...`: make, list and revoke the API's keys; give the plans from before the first key an owner."""

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer

from app.storage.cli import DataDirOption, command_settings, require_current_schema
from app.storage.db import Database


api_keys = typer.Typer(
    help="API keys: while one exists, every request needs one.", no_args_is_help=True, rich_markup_mode=None
)


@contextmanager
def _database(data_dir: Path | None) -> Iterator[Database]:
    """The command's database (its schema must be current), disposed of when the command is done."""
    settings = command_settings(data_dir=data_dir)
    require_current_schema(settings.sqlalchemy_url, "api-key")
    database = Database.from_settings(settings)
    try:
        yield database
    finally:
        database.dispose()


@api_keys.command("create")
def create_key(
    name: Annotated[str, typer.Option(help="who or what the key is for")],
    data_dir: DataDirOption = None,
) -> None:
    """Make an API key; it is printed once and stored only as its sha256."""
    from app.storage.plans import create_api_key

    with _database(data_dir) as database, database.write() as session:
        new = create_api_key(session, name)
        key_id = new.record.id
    typer.echo(f"created API key {key_id} ({name}); it is shown only now, keep it secret:", err=True)
    typer.echo(new.raw_key)


@api_keys.command("list")
def list_keys(data_dir: DataDirOption = None) -> None:
    """List API keys (id, prefix, name, created, revoked); never the keys themselves."""
    from app.storage.plans import list_api_keys

    with _database(data_dir) as database, database.read() as session:
        for key in list_api_keys(session):
            revoked = f"revoked {key.revoked_at:%Y-%m-%d %H:%M}" if key.revoked_at else "active"
            typer.echo(f"{key.id}  {key.prefix}...  {key.name}  created {key.created_at:%Y-%m-%d %H:%M}  {revoked}")


@api_keys.command("revoke")
def revoke_key(key_id: Annotated[str, typer.Argument(metavar="KEY_ID", help="the key's id (from `t3 api-key list`)")], data_dir: DataDirOption = None) -> None:
    """Revoke an API key; requests with it get 401 from now on."""
    from app.storage.plans import revoke_api_key

    with _database(data_dir) as database, database.write() as session:
        revoked = revoke_api_key(session, key_id)
    if not revoked:
        typer.echo(f"no active API key {key_id!r}", err=True)
        raise typer.Exit(1)
    typer.echo(f"revoked API key {key_id}")


@api_keys.command("assign-unowned")
def assign_unowned(
    to: Annotated[str, typer.Option("--to", help="the id of the key to own them (from `t3 api-key list`)")],
    data_dir: DataDirOption = None,
) -> None:
    """Give the plans made before the first API key (they have no owner) to one key, which reads them again."""
    from app.storage.plans import assign_unowned_plans
    from app.storage.scenarios import assign_unowned_scenarios

    with _database(data_dir) as database, database.write() as session:
        assigned = assign_unowned_plans(session, to)
        scenarios, clashing = assign_unowned_scenarios(session, to) if assigned is not None else (0, [])
    if assigned is None:
        typer.echo(f"no active API key {to!r}: pass the id of one from `t3 api-key list`", err=True)
        raise typer.Exit(1)
    typer.echo(f"gave {assigned} plan{'' if assigned == 1 else 's'} without an owner to API key {to}")
    if scenarios or clashing:
        typer.echo(f"gave {scenarios} scenario{'' if scenarios == 1 else 's'} without an owner to API key {to}")
    if clashing:
        typer.echo(f"kept without an owner (the key has scenarios of these names): {', '.join(clashing)}", err=True)


def register(cli: typer.Typer) -> None:
    cli.add_typer(api_keys, name="api-key")
