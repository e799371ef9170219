// A small continuous culture served by node-opcua (code no one in pbrlab wrote), under an address space that is
// NOT the virtual reactor's: another namespace URI, other browse names, one node given by a string node id.
//
// Plant: logistic growth washed out by the dilution rate D written by the client,
//   dX/dt = mu_max (1 - X / X_max) X - D X          X [kg m^-3], t [h], D [h^-1]
// advanced by its exact solution over each step of H h with the D in force (r = mu_max - D, K = X_max r / mu_max):
//   X+ = K X / (X + (K - X) exp(-r H))   (r != 0),   X+ = X / (1 + (mu_max / X_max) X H)   (r = 0).
// One step every WALL_MS ms of wall time. Each step publishes Density, then the pump's Actual rate, then
// SimTime last, all with SourceTimestamp = EPOCH + t h. A FeedRate outside [0, D_MAX] is refused with BadOutOfRange.
//
// Usage: node plant_server.js PORT [WALL_MS=40]   (prints "READY <port> <namespace URI>" once it listens on 127.0.0.1)

"use strict";
const {
    OPCUAServer, Variant, DataType, StatusCodes, MessageSecurityMode, SecurityPolicy,
} = require("node-opcua");

const NS = "urn:example:bioplant";
const MU_MAX = 0.08, X_MAX = 2.0, D_MAX = 0.5, H = 0.1, X0 = 0.5, Q0 = 450.0;
const EPOCH = Date.UTC(2026, 0, 1);

function advance(X, D, h) {
    const r = MU_MAX - D;
    if (r === 0) return X / (1 + (MU_MAX / X_MAX) * X * h);
    const K = X_MAX * r / MU_MAX;
    return K * X / (X + (K - X) * Math.exp(-r * h));
}

async function main() {
    const port = Number(process.argv[2]);
    const WALL_MS = Number(process.argv[3] || 40);
    if (!Number.isInteger(port) || port <= 0 || port > 65535 || !(WALL_MS >= 1 && WALL_MS <= 60000)) {
        console.error(`plant_server: bad port ${process.argv[2]} or step ${process.argv[3]} ms`);
        process.exit(2);
    }
    const server = new OPCUAServer({
        port, hostname: "127.0.0.1", resourcePath: "/plant",
        securityModes: [MessageSecurityMode.None], securityPolicies: [SecurityPolicy.None], allowAnonymous: true,
        buildInfo: { productName: "bioplant (node-opcua interop plant)" },
    });
    await server.initialize();
    const space = server.engine.addressSpace;
    const ns = space.registerNamespace(NS);
    const plant = ns.addObject({ organizedBy: space.rootFolder.objects, browseName: "BioPlant" });
    const culture = ns.addObject({ componentOf: plant, browseName: "Culture" });
    const pump = ns.addObject({ componentOf: plant, browseName: "Pump" });
    const lamp = ns.addObject({ componentOf: plant, browseName: "Lamp" });
    const dbl = (parent, name, extra = {}) => ns.addVariable({
        componentOf: parent, browseName: name, dataType: "Double", ...extra,
    });
    const density = dbl(culture, "Density");
    const intensity = dbl(lamp, "Intensity");
    const actual = dbl(pump, "ActualRate");
    const simTime = dbl(plant, "SimTime");
    const step = ns.addVariable({ componentOf: plant, browseName: "Step", dataType: "UInt32" });

    let t = 0, k = 0, X = X0, D = 0.0, Dset = 0.0;
    const feed = ns.addVariable({
        componentOf: pump, browseName: "FeedRate", nodeId: "s=Pump.FeedRate", dataType: "Double", minimumSamplingInterval: 100,
        accessLevel: "CurrentRead | CurrentWrite", userAccessLevel: "CurrentRead | CurrentWrite",
        value: {
            get: () => new Variant({ dataType: DataType.Double, value: Dset }),
            set: (variant) => {
                if (variant.dataType !== DataType.Double) return StatusCodes.BadTypeMismatch;
                if (!(variant.value >= 0 && variant.value <= D_MAX)) return StatusCodes.BadOutOfRange;
                Dset = variant.value;
                return StatusCodes.Good;
            },
        },
    });
    void feed;

    function publish() {
        const when = new Date(EPOCH + t * 3600e3);
        const put = (node, dataType, value) => node.setValueFromSource({ dataType, value }, StatusCodes.Good, when);
        put(density, DataType.Double, X);
        put(intensity, DataType.Double, Q0);
        put(actual, DataType.Double, D);
        put(step, DataType.UInt32, k);
        put(simTime, DataType.Double, t);
    }
    publish();
    await server.start();
    setInterval(() => {
        D = Dset;  // the pump applies the rate set before this step
        X = advance(X, D, H);
        k += 1;
        t = k * H;
        publish();
    }, WALL_MS);
    console.log(`READY ${port} ${NS}`);
    const stop = async () => { await server.shutdown(0); process.exit(0); };
    process.on("SIGTERM", stop);
    process.on("SIGINT", stop);
}

main().catch((err) => { console.error(`plant_server: ${err && err.message}`); process.exit(1); });
