from tests.storage.databases import database_url, db  # fixtures
